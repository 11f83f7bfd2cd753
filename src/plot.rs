//! The paper's figures (Figs. 3–6) as PNG and SVG: path following, tracking errors, control
//! inputs and a zoom on the steady-state control inputs, from an MCAP log (`asv log plot`) or
//! from in-process simulations with every law overlaid (`asv sim --compare --plot DIR`).
//!
//! Drawing uses `plotters` with no system library: SVG text is left to the viewer, and PNG text
//! is rasterised by ab_glyph from a TrueType/OpenType file found at run time (`ASV_PLOT_FONT`,
//! then the usual system font folders). Without one, the figures are still written — the PNGs
//! without text — after a warning.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::OnceLock;

use asv_recorder::Log;
use asv_shared::DaemonError;
use asv_shared::config::LawKind;
use asv_shared::metrics::STEADY_FROM_S;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind,
};

use crate::sim::SimRun;

/// Environment variable naming the font file for PNG text; `none` draws PNGs without text.
pub const FONT_ENV: &str = "ASV_PLOT_FONT";

/// The figures, as file stems (each is written as `.png` and `.svg`), in the paper's order.
pub const FIGURES: [&str; 4] = [
    "fig3-path",
    "fig4-errors",
    "fig5-inputs",
    "fig6-inputs-zoom",
];

/// One time step of a trace: the pose, and the reference and thrust where known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub eta: [f64; 3],
    pub eta_d: Option<[f64; 3]>,
    pub tau: Option<[f64; 3]>,
}

/// One vessel trajectory to draw (one law).
#[derive(Debug, Clone)]
pub struct Trace {
    pub label: String,
    pub color: RGBColor,
    pub samples: Vec<Sample>,
}

/// What the figures show: one trace per law, and what they are of (for the titles).
#[derive(Debug, Clone)]
pub struct PlotData {
    pub subject: String,
    pub traces: Vec<Trace>,
}

/// The legend name of a law, as the paper calls them.
pub fn law_label(law: LawKind) -> &'static str {
    match law {
        LawKind::MpStsmc => "MP-STSMC",
        LawKind::SmMpc => "SM-MPC",
        LawKind::Stsmc => "STSMC",
        LawKind::Lmpc => "MPC (lmpc)",
    }
}

/// The colour of a law, the same in every figure.
pub fn law_color(law: LawKind) -> RGBColor {
    match law {
        LawKind::MpStsmc => RGBColor(214, 39, 40),
        LawKind::SmMpc => RGBColor(255, 127, 14),
        LawKind::Stsmc => RGBColor(31, 119, 180),
        LawKind::Lmpc => RGBColor(44, 160, 44),
    }
}

const REFERENCE_COLOR: RGBColor = RGBColor(0, 0, 0);
const UNKNOWN_LAW_COLOR: RGBColor = RGBColor(148, 103, 189);

impl PlotData {
    /// The traces of simulated runs (one per law, as `asv sim` made them).
    pub fn from_runs(subject: &str, runs: &[SimRun]) -> Self {
        let traces = runs
            .iter()
            .map(|r| Trace {
                label: law_label(r.law).to_owned(),
                color: law_color(r.law),
                samples: r
                    .samples
                    .iter()
                    .map(|s| Sample {
                        t: s.t_s,
                        eta: s.eta,
                        eta_d: Some(s.eta_d),
                        tau: Some(s.tau),
                    })
                    .collect(),
            })
            .collect();
        Self {
            subject: subject.to_owned(),
            traces,
        }
    }

    /// The trace of a log: each state of the last plant run (the plant's sequence restarts with
    /// the plant) with the reference of the same sequence number and the command answering it.
    /// Fails if the log has no state.
    pub fn from_log(subject: &str, log: &Log) -> Result<Self, DaemonError> {
        if log.states.is_empty() {
            return Err(DaemonError::Failed(format!(
                "{subject}: the log has no /asv/state messages: nothing to plot"
            )));
        }
        let state_start = last_run_start(log.states.iter().map(|s| s.seq));
        if state_start > 0 {
            tracing::warn!("{subject}: the plant restarted during the log; plotting its last run");
        }
        let mut states: Vec<_> = log.states[state_start..].iter().collect();
        states.sort_by_key(|s| s.seq);
        states.dedup_by_key(|s| s.seq);

        let ref_start = last_run_start(log.references.iter().map(|r| r.seq));
        let mut refs = HashMap::with_capacity(log.references.len() - ref_start);
        for r in &log.references[ref_start..] {
            refs.entry(r.seq).or_insert(r.eta_d);
        }
        let cmd_start = last_run_start(log.commands.iter().map(|c| c.state_seq));
        let commands = &log.commands[cmd_start..];
        let mut taus = HashMap::with_capacity(commands.len());
        let mut law_counts: HashMap<u32, usize> = HashMap::new();
        for c in commands {
            taus.entry(c.state_seq).or_insert(c.tau);
            *law_counts.entry(c.controller_id).or_default() += 1;
        }
        let law = law_counts
            .into_iter()
            .max_by_key(|&(id, n)| (n, std::cmp::Reverse(id)))
            .and_then(|(id, _)| LawKind::from_id(id));
        let (label, color) = match law {
            Some(l) => (law_label(l).to_owned(), law_color(l)),
            None if commands.is_empty() => (
                "vessel (no commands in the log)".to_owned(),
                UNKNOWN_LAW_COLOR,
            ),
            None => ("unknown controller".to_owned(), UNKNOWN_LAW_COLOR),
        };
        let samples = states
            .iter()
            .map(|s| Sample {
                t: s.t,
                eta: s.eta,
                eta_d: refs.get(&s.seq).copied(),
                tau: taus.get(&s.seq).copied(),
            })
            .collect();
        Ok(Self {
            subject: subject.to_owned(),
            traces: vec![Trace {
                label,
                color,
                samples,
            }],
        })
    }
}

/// Index where the last run of a sequence starts: after its last decrease.
fn last_run_start(seqs: impl Iterator<Item = u64>) -> usize {
    let mut start = 0;
    let mut prev: Option<u64> = None;
    for (i, s) in seqs.enumerate() {
        if prev.is_some_and(|p| s < p) {
            start = i;
        }
        prev = Some(s);
    }
    start
}

// ---------------------------------------------------------------------------------------------
// Fonts

#[derive(Debug)]
struct FontState {
    /// The font file registered for PNG text, if any.
    path: Option<PathBuf>,
    /// The font has the Greek letters and symbols of the labels.
    symbols: bool,
}

/// Characters the labels use besides ASCII.
const SYMBOLS: &str = "ψτ·≥—";

const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/liberation2/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/noto/NotoSans-Regular.ttf",
    "/usr/share/fonts/noto/NotoSans-Regular.ttf",
    "/usr/share/fonts/google-noto/NotoSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
    "/usr/share/fonts/gnu-free/FreeSans.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "/Library/Fonts/Arial.ttf",
];

fn font_dirs() -> Vec<PathBuf> {
    let mut dirs = vec![
        PathBuf::from("/usr/share/fonts"),
        PathBuf::from("/usr/local/share/fonts"),
    ];
    if let Some(home) = std::env::var_os("HOME") {
        let home = PathBuf::from(home);
        dirs.push(home.join(".local/share/fonts"));
        dirs.push(home.join(".fonts"));
    }
    dirs
}

/// Font files under `dir` (bounded depth and count), upright sans faces first.
fn scan_fonts(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) {
    if depth > 5 || out.len() > 2000 {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            scan_fonts(&p, depth + 1, out);
        } else if p
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("ttf") || e.eq_ignore_ascii_case("otf"))
        {
            out.push(p);
        }
    }
}

fn font_rank(p: &Path) -> u32 {
    let name = p
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let styled = [
        "bold",
        "italic",
        "oblique",
        "light",
        "thin",
        "black",
        "condensed",
        "mono",
        "math",
        "emoji",
        "symbol",
    ];
    u32::from(!name.contains("sans")) + 2 * u32::from(styled.iter().any(|s| name.contains(s)))
}

/// Reads and registers `path` as the sans-serif font; `None` if it is not a usable font.
fn load_font(path: &Path) -> Option<FontState> {
    use ab_glyph::Font;
    let bytes = std::fs::read(path).ok()?;
    let font = ab_glyph::FontRef::try_from_slice(&bytes).ok()?;
    if font.glyph_id('A').0 == 0 {
        return None;
    }
    let symbols = SYMBOLS.chars().all(|c| font.glyph_id(c).0 != 0);
    // plotters keeps fonts for the life of the process; this is done once.
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).ok()?;
    Some(FontState {
        path: Some(path.to_owned()),
        symbols,
    })
}

fn find_font() -> FontState {
    let none = FontState {
        path: None,
        symbols: false,
    };
    match std::env::var_os(FONT_ENV) {
        Some(v) if v == "none" => {
            tracing::warn!(
                "{FONT_ENV}=none: the PNG figures are drawn without text, the SVG figures keep theirs"
            );
            return none;
        }
        Some(v) if !v.is_empty() => {
            let p = PathBuf::from(&v);
            if let Some(f) = load_font(&p) {
                return f;
            }
            tracing::warn!(
                "{FONT_ENV}={}: not a readable TrueType/OpenType font; looking in the system font folders",
                p.display()
            );
        }
        _ => {}
    }
    for c in FONT_CANDIDATES {
        if let Some(f) = load_font(Path::new(c)) {
            return f;
        }
    }
    let mut found = Vec::new();
    for d in font_dirs() {
        scan_fonts(&d, 0, &mut found);
    }
    found.sort_by_key(|p| font_rank(p));
    for p in found.iter().take(50) {
        if let Some(f) = load_font(p) {
            return f;
        }
    }
    tracing::warn!(
        "no TrueType/OpenType font found (looked in /usr/share/fonts, /usr/local/share/fonts, ~/.local/share/fonts, ~/.fonts): \
         the PNG figures are drawn without text, the SVG figures keep theirs; set {FONT_ENV}=FILE.ttf to choose one"
    );
    none
}

fn fonts() -> &'static FontState {
    static FONTS: OnceLock<FontState> = OnceLock::new();
    FONTS.get_or_init(|| {
        let f = find_font();
        if let Some(p) = &f.path {
            tracing::debug!("PNG text font: {}", p.display());
        }
        f
    })
}

/// A backend that never needs a font file for layout: with no font registered it estimates
/// text sizes from the character count, and draws text only if the backend needs no font to do
/// so (SVG leaves text to the viewer; the bitmap backend rasterises it).
struct TextSafe<B> {
    inner: B,
    have_font: bool,
    draw_text: bool,
}

impl<B: DrawingBackend> DrawingBackend for TextSafe<B> {
    type ErrorType = B::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }
    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.ensure_prepared()
    }
    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.present()
    }
    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_pixel(point, color)
    }
    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_line(from, to, style)
    }
    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }
    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_path(path, style)
    }
    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_circle(center, radius, style, fill)
    }
    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.fill_polygon(vert, style)
    }
    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        if self.draw_text {
            self.inner.draw_text(text, style, pos)
        } else {
            Ok(())
        }
    }
    fn estimate_text_size<S: BackendTextStyle>(
        &self,
        text: &str,
        style: &S,
    ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        if self.have_font {
            return self.inner.estimate_text_size(text, style);
        }
        let size = style.size();
        Ok((
            (0.58 * size * text.chars().count() as f64).ceil() as u32,
            (0.9 * size).ceil() as u32,
        ))
    }
    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.blit_bitmap(pos, size, src)
    }
}

// ---------------------------------------------------------------------------------------------
// Figures as data

#[derive(Debug, Clone, Copy)]
enum Layout {
    /// Panels stacked top to bottom.
    Stack,
    /// The first panel on the left, the others stacked on the right.
    Path,
}

#[derive(Debug, Clone)]
struct Curve {
    color: RGBColor,
    dashed: bool,
    /// Continuous pieces (a missing or non-finite value breaks the line).
    segments: Vec<Vec<(f64, f64)>>,
}

#[derive(Debug, Clone)]
struct Panel {
    x_label: String,
    y_label: String,
    x_range: (f64, f64),
    y_range: (f64, f64),
    curves: Vec<Curve>,
}

#[derive(Debug, Clone)]
struct LegendEntry {
    label: String,
    color: RGBColor,
    dashed: bool,
}

#[derive(Debug, Clone)]
struct Figure {
    stem: &'static str,
    title: String,
    legend: Vec<LegendEntry>,
    layout: Layout,
    size: (u32, u32),
    panels: Vec<Panel>,
}

/// Values beyond this are not drawn (a diverging run would squash every other curve).
const PLOT_LIMIT: f64 = 1e12;

fn plottable(v: f64) -> bool {
    v.is_finite() && v.abs() < PLOT_LIMIT
}

/// Splits `points` into continuous pieces at missing or unplottable values.
fn segments(points: impl Iterator<Item = Option<(f64, f64)>>) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut cur = Vec::new();
    for p in points {
        match p {
            Some((x, y)) if plottable(x) && plottable(y) => cur.push((x, y)),
            _ => {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
            }
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// The range of the values, widened by `pad` of its span on each side; never empty.
fn data_range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| plottable(*v))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let min_span = (0.5 * (lo.abs() + hi.abs()) * 1e-6).max(1e-9);
    if span < min_span {
        let half = (0.1 * lo.abs().max(hi.abs()))
            .max(if lo.abs().max(hi.abs()) < 1e-9 {
                1.0
            } else {
                0.0
            })
            .max(min_span);
        return (lo - half, hi + half);
    }
    (lo - pad * span, hi + pad * span)
}

fn curves_range(curves: &[Curve], axis: usize, pad: f64) -> (f64, f64) {
    data_range(
        curves
            .iter()
            .flat_map(|c| c.segments.iter().flatten())
            .map(|p| if axis == 0 { p.0 } else { p.1 }),
        pad,
    )
}

/// Labels, with ASCII stand-ins for a font without the symbols.
struct Labels {
    symbols: bool,
}

impl Labels {
    fn s<'a>(&self, fancy: &'a str, plain: &'a str) -> &'a str {
        if self.symbols { fancy } else { plain }
    }
}

/// Builds the four figures of `data`.
fn build_figures(data: &PlotData, labels: &Labels) -> Vec<Figure> {
    let reference = data
        .traces
        .iter()
        .find(|t| t.samples.iter().any(|s| s.eta_d.is_some()));
    let ref_entry = LegendEntry {
        label: "reference".to_owned(),
        color: REFERENCE_COLOR,
        dashed: true,
    };
    let law_entries: Vec<LegendEntry> = data
        .traces
        .iter()
        .map(|t| LegendEntry {
            label: t.label.clone(),
            color: t.color,
            dashed: false,
        })
        .collect();
    // Drawn last to first: the first trace (MP-STSMC in a comparison) ends up on top.
    let law_curves = |f: &dyn Fn(&Sample) -> Option<(f64, f64)>| -> Vec<Curve> {
        data.traces
            .iter()
            .rev()
            .map(|t| Curve {
                color: t.color,
                dashed: false,
                segments: segments(t.samples.iter().map(f)),
            })
            .collect()
    };
    let ref_curve = |f: &dyn Fn(&Sample) -> Option<(f64, f64)>| -> Option<Curve> {
        reference.map(|t| Curve {
            color: REFERENCE_COLOR,
            dashed: true,
            segments: segments(t.samples.iter().map(f)),
        })
    };
    let time_range = data_range(
        data.traces
            .iter()
            .flat_map(|t| t.samples.iter().map(|s| s.t)),
        0.0,
    );
    let dash = labels.s(" — ", " - ");
    let subject = &data.subject;

    let pose_names = [("x", "m"), ("y", "m"), (labels.s("ψ", "psi"), "rad")];
    let thrust_names = [
        (labels.s("τ_u", "tau_u"), "surge", "N"),
        (labels.s("τ_v", "tau_v"), "sway", "N"),
        (labels.s("τ_r", "tau_r"), "yaw", labels.s("N·m", "N m")),
    ];

    let panel =
        |x_label: &str, y_label: String, curves: Vec<Curve>, x_range: Option<(f64, f64)>| {
            let x_range = x_range.unwrap_or_else(|| curves_range(&curves, 0, 0.05));
            let y_range = curves_range(&curves, 1, 0.06);
            Panel {
                x_label: x_label.to_owned(),
                y_label,
                x_range,
                y_range,
                curves,
            }
        };

    // Fig. 3: the x–y path, and each pose component against its reference.
    let mut path_panels = Vec::new();
    let mut xy = law_curves(&|s| Some((s.eta[0], s.eta[1])));
    xy.extend(ref_curve(&|s| s.eta_d.map(|d| (d[0], d[1]))));
    path_panels.push(panel("x (m)", "y (m)".to_owned(), xy, None));
    for (i, (name, unit)) in pose_names.iter().enumerate() {
        let mut c = law_curves(&|s| Some((s.t, s.eta[i])));
        c.extend(ref_curve(&|s| s.eta_d.map(|d| (s.t, d[i]))));
        path_panels.push(panel(
            "t (s)",
            format!("{name} ({unit})"),
            c,
            Some(time_range),
        ));
    }
    let mut path_legend = law_entries.clone();
    if reference.is_some() {
        path_legend.push(ref_entry);
    }

    // Fig. 4: tracking errors e = η − η_d.
    let error_panels = pose_names
        .iter()
        .enumerate()
        .map(|(i, (name, unit))| {
            let c = law_curves(&|s| s.eta_d.map(|d| (s.t, s.eta[i] - d[i])));
            panel("t (s)", format!("e_{name} ({unit})"), c, Some(time_range))
        })
        .collect();

    // Fig. 5: control inputs.
    let input_panels = (0..3)
        .map(|i| {
            let (name, what, unit) = thrust_names[i];
            panel(
                "t (s)",
                format!("{name} {what} ({unit})"),
                law_curves(&|s| s.tau.map(|u| (s.t, u[i]))),
                Some(time_range),
            )
        })
        .collect();

    // Fig. 6: the control inputs over the steady window, autoscaled to it.
    let (t0, t1) = time_range;
    let (zoom_from, zoom_what) = if t1 > STEADY_FROM_S {
        (
            STEADY_FROM_S,
            format!(
                "t {} {STEADY_FROM_S:.0} s, the steady window",
                labels.s("≥", ">=")
            ),
        )
    } else {
        let from = t0 + 0.5 * (t1 - t0);
        (
            from,
            format!(
                "t {} {from:.2} s, the second half of a run shorter than {STEADY_FROM_S:.0} s",
                labels.s("≥", ">=")
            ),
        )
    };
    let zoom_panels = (0..3)
        .map(|i| {
            let (name, what, unit) = thrust_names[i];
            let c = law_curves(&|s| {
                s.tau
                    .filter(|_| s.t >= zoom_from - 1e-9)
                    .map(|u| (s.t, u[i]))
            });
            panel(
                "t (s)",
                format!("{name} {what} ({unit})"),
                c,
                Some((zoom_from, t1.max(zoom_from + 1e-3))),
            )
        })
        .collect();

    vec![
        Figure {
            stem: FIGURES[0],
            title: format!("Path following{dash}{subject}"),
            legend: path_legend,
            layout: Layout::Path,
            size: (1600, 1000),
            panels: path_panels,
        },
        Figure {
            stem: FIGURES[1],
            title: format!("Tracking errors{dash}{subject}"),
            legend: law_entries.clone(),
            layout: Layout::Stack,
            size: (1200, 1000),
            panels: error_panels,
        },
        Figure {
            stem: FIGURES[2],
            title: format!("Control inputs{dash}{subject}"),
            legend: law_entries.clone(),
            layout: Layout::Stack,
            size: (1200, 1000),
            panels: input_panels,
        },
        Figure {
            stem: FIGURES[3],
            title: format!("Control inputs, zoomed ({zoom_what}){dash}{subject}"),
            legend: law_entries,
            layout: Layout::Stack,
            size: (1200, 1000),
            panels: zoom_panels,
        },
    ]
}

// ---------------------------------------------------------------------------------------------
// Drawing

const FONT: &str = "sans-serif";

/// Tick labels with as many decimals as the tick spacing needs, trailing zeros dropped.
fn tick_label(v: f64, lo: f64, hi: f64) -> String {
    let step = (hi - lo).abs() / 6.0;
    let decimals = if step > 0.0 && step.is_finite() {
        ((-step.log10()).ceil() + 1.0).clamp(0.0, 10.0) as usize
    } else {
        3
    };
    let mut s = format!("{v:.decimals$}");
    if s.contains('.') {
        s = s.trim_end_matches('0').trim_end_matches('.').to_owned();
    }
    if s == "-0" { "0".to_owned() } else { s }
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry],
) -> DrawResult<DB> {
    let style = TextStyle::from((FONT, 19).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let (sample_w, gap, spacing) = (40i32, 8i32, 30i32);
    let mut widths = Vec::with_capacity(entries.len());
    for e in entries {
        widths.push(area.estimate_text_size(&e.label, &style)?.0 as i32);
    }
    let total: i32 = widths.iter().map(|w| sample_w + gap + w).sum::<i32>()
        + spacing * (entries.len() as i32 - 1).max(0);
    let (w, h) = area.dim_in_pixel();
    let mut x = ((w as i32 - total) / 2).max(5);
    let y = h as i32 / 2;
    for (e, tw) in entries.iter().zip(widths) {
        let line = Color::stroke_width(&e.color, 3);
        if e.dashed {
            area.draw(&PathElement::new(vec![(x, y), (x + 14, y)], line))?;
            area.draw(&PathElement::new(
                vec![(x + 24, y), (x + sample_w, y)],
                line,
            ))?;
        } else {
            area.draw(&PathElement::new(vec![(x, y), (x + sample_w, y)], line))?;
        }
        area.draw(&Text::new(
            e.label.clone(),
            (x + sample_w + gap, y),
            style.clone(),
        ))?;
        x += sample_w + gap + tw + spacing;
    }
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> DrawResult<DB> {
    let (x0, x1) = p.x_range;
    let (y0, y1) = p.y_range;
    let mut chart = ChartBuilder::on(area)
        .margin_top(8)
        .margin_bottom(4)
        .margin_left(8)
        .margin_right(24)
        .x_label_area_size(48)
        .y_label_area_size(84)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    let fx = move |v: &f64| tick_label(*v, x0, x1);
    let fy = move |v: &f64| tick_label(*v, y0, y1);
    chart
        .configure_mesh()
        .x_desc(p.x_label.as_str())
        .y_desc(p.y_label.as_str())
        .x_labels(9)
        .y_labels(6)
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .bold_line_style(RGBColor(205, 205, 205))
        .light_line_style(RGBColor(238, 238, 238))
        .axis_style(RGBColor(60, 60, 60))
        .draw()?;
    for c in &p.curves {
        let style = Color::stroke_width(&c.color, 2);
        for seg in &c.segments {
            if c.dashed {
                chart.draw_series(DashedLineSeries::new(seg.iter().copied(), 9, 6, style))?;
            } else {
                chart.draw_series(LineSeries::new(seg.iter().copied(), style))?;
            }
        }
    }
    Ok(())
}

fn draw_figure<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, fig: &Figure) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let (header, body) = root.split_vertically(96);
    let (title_area, legend_area) = header.split_vertically(48);
    let title_style = TextStyle::from((FONT, 26).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    let (w, _) = title_area.dim_in_pixel();
    title_area.draw(&Text::new(
        fig.title.clone(),
        (w as i32 / 2, 28),
        title_style,
    ))?;
    draw_legend(&legend_area, &fig.legend)?;
    let body = body.margin(0, 8, 8, 8);
    match fig.layout {
        Layout::Stack => {
            for (area, p) in body
                .split_evenly((fig.panels.len().max(1), 1))
                .iter()
                .zip(&fig.panels)
            {
                draw_panel(area, p)?;
            }
        }
        Layout::Path => {
            let (bw, _) = body.dim_in_pixel();
            let (left, right) = body.split_horizontally((bw as f64 * 0.46) as u32);
            if let Some((first, rest)) = fig.panels.split_first() {
                draw_panel(&left, first)?;
                for (area, p) in right.split_evenly((rest.len().max(1), 1)).iter().zip(rest) {
                    draw_panel(area, p)?;
                }
            }
        }
    }
    root.present()?;
    Ok(())
}

fn render_svg(fig: &Figure) -> Result<String, String> {
    let mut out = String::new();
    {
        let backend = TextSafe {
            inner: SVGBackend::with_string(&mut out, fig.size),
            have_font: fonts().path.is_some(),
            draw_text: true,
        };
        draw_figure(&backend.into_drawing_area(), fig).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

fn render_png(fig: &Figure) -> Result<Vec<u8>, String> {
    let (w, h) = fig.size;
    let mut rgb = vec![255u8; w as usize * h as usize * 3];
    {
        let have_font = fonts().path.is_some();
        let backend = TextSafe {
            inner: BitMapBackend::with_buffer(&mut rgb, fig.size),
            have_font,
            draw_text: have_font,
        };
        draw_figure(&backend.into_drawing_area(), fig).map_err(|e| e.to_string())?;
    }
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(&rgb).map_err(|e| e.to_string())?;
    writer.finish().map_err(|e| e.to_string())?;
    Ok(out)
}

/// Creates `dir` if needed; an existing non-directory is a usage error.
fn prepare_dir(dir: &Path) -> Result<(), DaemonError> {
    if dir.exists() && !dir.is_dir() {
        return Err(DaemonError::Usage(format!(
            "{}: exists and is not a directory (the figures need a directory)",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir).map_err(|e| {
        DaemonError::io(
            format!("creating the figure directory {}", dir.display()),
            e,
        )
    })
}

/// Draws the four figures of `data` into `dir` (created if needed) as PNG and SVG and returns
/// the files written.
pub fn write_figures(data: &PlotData, dir: &Path) -> Result<Vec<PathBuf>, DaemonError> {
    prepare_dir(dir)?;
    let font = fonts();
    let svg_figures = build_figures(data, &Labels { symbols: true });
    let png_figures = if font.symbols {
        svg_figures.clone()
    } else {
        build_figures(data, &Labels { symbols: false })
    };
    let mut written = Vec::with_capacity(2 * FIGURES.len());
    for (svg_fig, png_fig) in svg_figures.iter().zip(&png_figures) {
        let failed = |fmt: &str, e: String| {
            DaemonError::Failed(format!("drawing {}.{fmt}: {e}", svg_fig.stem))
        };
        let png_bytes = render_png(png_fig).map_err(|e| failed("png", e))?;
        let svg_text = render_svg(svg_fig).map_err(|e| failed("svg", e))?;
        for (ext, bytes) in [("png", png_bytes.as_slice()), ("svg", svg_text.as_bytes())] {
            let path = dir.join(format!("{}.{ext}", svg_fig.stem));
            std::fs::write(&path, bytes)
                .map_err(|e| DaemonError::io(format!("writing {}", path.display()), e))?;
            written.push(path);
        }
    }
    Ok(written)
}

/// The default figure directory of a log: `<log stem>-plots/` beside it.
pub fn default_out_dir(file: &Path) -> PathBuf {
    let stem = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "log".to_owned());
    file.with_file_name(format!("{stem}-plots"))
}

fn print_written(files: &[PathBuf], to_stderr: bool) {
    for f in files {
        if to_stderr {
            eprintln!("{}", f.display());
        } else {
            println!("{}", f.display());
        }
    }
}

/// `asv log plot FILE [-o DIR]`.
pub fn log_plot(file: &Path, out: Option<&Path>) -> Result<ExitCode, DaemonError> {
    let log = asv_recorder::read_log(file)?;
    let subject = file.file_name().map_or_else(
        || file.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let data = PlotData::from_log(&subject, &log)?;
    let dir = out.map_or_else(|| default_out_dir(file), Path::to_path_buf);
    let files = write_figures(&data, &dir)?;
    print_written(&files, false);
    Ok(ExitCode::SUCCESS)
}

/// `asv sim [--compare] --plot DIR`: the figures of the simulated runs, every law overlaid. The
/// file list goes to stderr when stdout carries JSON.
pub fn sim_plot(
    scenario: &str,
    runs: &[SimRun],
    dir: &Path,
    json_on_stdout: bool,
) -> Result<(), DaemonError> {
    let subject = if runs.len() > 1 {
        format!("scenario {scenario}, all laws")
    } else {
        format!("scenario {scenario}")
    };
    let files = write_figures(&PlotData::from_runs(&subject, runs), dir)?;
    print_written(&files, json_on_stdout);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_never_empty() {
        assert_eq!(data_range([].into_iter(), 0.1), (-1.0, 1.0));
        let (lo, hi) = data_range([0.0, 0.0].into_iter(), 0.1);
        assert!(lo < 0.0 && hi > 0.0);
        let (lo, hi) = data_range([5.0, f64::NAN, 5.0, f64::INFINITY].into_iter(), 0.1);
        assert!(lo < 5.0 && hi > 5.0 && hi - lo < 2.0);
        let (lo, hi) = data_range([1.0, 3.0].into_iter(), 0.5);
        assert_eq!((lo, hi), (0.0, 4.0));
    }

    #[test]
    fn lines_break_at_gaps() {
        let s = segments(
            [
                Some((0.0, 1.0)),
                Some((1.0, 2.0)),
                None,
                Some((2.0, f64::NAN)),
                Some((3.0, 1.0)),
            ]
            .into_iter(),
        );
        assert_eq!(s, vec![vec![(0.0, 1.0), (1.0, 2.0)], vec![(3.0, 1.0)]]);
    }

    #[test]
    fn tick_labels() {
        assert_eq!(tick_label(0.2, 0.0, 1.0), "0.2");
        assert_eq!(tick_label(-0.0, -1.0, 1.0), "0");
        assert_eq!(tick_label(20.0, 0.0, 40.0), "20");
        assert_eq!(tick_label(5.0125, 5.0, 5.03), "5.0125");
    }

    #[test]
    fn runs_restart_after_a_decrease() {
        assert_eq!(last_run_start([0, 1, 2, 3].into_iter()), 0);
        assert_eq!(last_run_start([0, 1, 2, 0, 1].into_iter()), 3);
        assert_eq!(last_run_start([0, 1, 1, 2].into_iter()), 0);
    }
}
