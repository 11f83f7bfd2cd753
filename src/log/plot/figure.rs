//! The figure model: figures made of panels of curves, with axes, titles and legends, built
//! from the plot data; nothing here draws.

use asv_shared::metrics::STEADY_FROM_S;
use plotters::style::RGBColor;

use super::FIGURES;
use super::data::{Curves, PlotData};
use super::reduce::{Polylines, plottable};

const REFERENCE_COLOR: RGBColor = RGBColor(0, 0, 0);

#[derive(Debug, Clone, Copy)]
pub(super) enum Layout {
    /// Panels stacked top to bottom.
    Stack,
    /// The first panel on the left, the others stacked on the right.
    Path,
}

#[derive(Debug, Clone)]
pub(super) struct Curve {
    pub(super) color: RGBColor,
    pub(super) dashed: bool,
    /// Continuous pieces (a missing or non-finite value breaks the line).
    pub(super) polylines: Vec<Vec<(f64, f64)>>,
}

#[derive(Debug, Clone)]
pub(super) struct Panel {
    pub(super) x_label: String,
    pub(super) y_label: String,
    pub(super) x_range: (f64, f64),
    pub(super) y_range: (f64, f64),
    pub(super) curves: Vec<Curve>,
    /// Vertical marks on a time axis: `(t, label)` (mode changes).
    pub(super) marks: Vec<(f64, String)>,
}

#[derive(Debug, Clone)]
pub(super) struct LegendEntry {
    pub(super) label: String,
    pub(super) color: RGBColor,
    pub(super) dashed: bool,
}

#[derive(Debug, Clone)]
pub(super) struct Figure {
    pub(super) stem: &'static str,
    pub(super) title: String,
    pub(super) legend: Vec<LegendEntry>,
    pub(super) layout: Layout,
    pub(super) size: (u32, u32),
    pub(super) panels: Vec<Panel>,
}

/// The range of the values, widened by `pad` of its span on each side; never empty.
pub(super) fn data_range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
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
            .flat_map(|c| c.polylines.iter().flatten())
            .map(|p| if axis == 0 { p.0 } else { p.1 }),
        pad,
    )
}

/// Where the zoom on the steady-state control inputs starts on the time axis `time_range`,
/// and how the title says it: the steady window, or the second half of a shorter run.
pub(super) fn zoom_window((t0, t1): (f64, f64)) -> (f64, String) {
    if t1 > STEADY_FROM_S {
        (
            STEADY_FROM_S,
            format!("t ≥ {STEADY_FROM_S:.0} s, the steady window"),
        )
    } else {
        let from = t0 + 0.5 * (t1 - t0);
        (
            from,
            format!("t ≥ {from:.2} s, the second half of a run shorter than {STEADY_FROM_S:.0} s"),
        )
    }
}

/// Builds the four figures of `data`.
pub(super) fn build_figures(data: &PlotData) -> Vec<Figure> {
    let reference = data.series.iter().find(|t| t.has_reference);
    let ref_entry = LegendEntry {
        label: "reference".to_owned(),
        color: REFERENCE_COLOR,
        dashed: true,
    };
    let law_entries: Vec<LegendEntry> = data
        .series
        .iter()
        .map(|t| LegendEntry {
            label: t.label.clone(),
            color: t.color,
            dashed: false,
        })
        .collect();
    // Drawn last to first: the first series (MP-STSMC in a comparison) ends up on top.
    let law_curves = |f: &dyn Fn(&Curves) -> &Polylines| -> Vec<Curve> {
        data.series
            .iter()
            .rev()
            .map(|t| Curve {
                color: t.color,
                dashed: false,
                polylines: f(&t.curves).clone(),
            })
            .collect()
    };
    let ref_curve = |f: &dyn Fn(&Curves) -> &Polylines| -> Option<Curve> {
        reference.map(|t| Curve {
            color: REFERENCE_COLOR,
            dashed: true,
            polylines: f(&t.curves).clone(),
        })
    };
    let time_range = data.time_range;
    let subject = &data.subject;

    let pose_names = [("x", "m"), ("y", "m"), ("ψ", "rad")];
    let thrust_names = [
        ("τ_u", "surge", "N"),
        ("τ_v", "sway", "N"),
        ("τ_r", "yaw", "N·m"),
    ];

    let panel =
        |x_label: &str, y_label: String, curves: Vec<Curve>, x_range: Option<(f64, f64)>| {
            let x_range = x_range.unwrap_or_else(|| curves_range(&curves, 0, 0.05));
            let y_range = curves_range(&curves, 1, 0.06);
            let on_time_axis = x_label == "t (s)";
            let marks = data
                .marks
                .iter()
                .filter(|(t, _)| on_time_axis && *t >= x_range.0 && *t <= x_range.1)
                .cloned()
                .collect();
            Panel {
                x_label: x_label.to_owned(),
                y_label,
                x_range,
                y_range,
                curves,
                marks,
            }
        };

    // Fig. 3: the x–y path, and each pose component against its reference.
    let mut path_panels = Vec::new();
    let mut xy = law_curves(&|c| &c.path);
    xy.extend(ref_curve(&|c| &c.ref_path));
    path_panels.push(panel("x (m)", "y (m)".to_owned(), xy, None));
    for (i, (name, unit)) in pose_names.iter().enumerate() {
        let mut c = law_curves(&|c| &c.pose[i]);
        c.extend(ref_curve(&|c| &c.ref_pose[i]));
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
            let c = law_curves(&|c| &c.error[i]);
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
                law_curves(&|c| &c.thrust[i]),
                Some(time_range),
            )
        })
        .collect();

    // Fig. 6: the control inputs over the steady window, autoscaled to it.
    let (_, t1) = time_range;
    let (zoom_from, zoom_what) = zoom_window(time_range);
    let zoom_panels = (0..3)
        .map(|i| {
            let (name, what, unit) = thrust_names[i];
            let c = law_curves(&|c| &c.zoom[i]);
            panel(
                "t (s)",
                format!("{name} {what} ({unit})"),
                c,
                Some((zoom_from, t1.max(zoom_from + 1e-3))),
            )
        })
        .collect();

    // The three time-series figures: panels stacked, one legend entry per law.
    let stack = |stem, title, panels| Figure {
        stem,
        title,
        legend: law_entries.clone(),
        layout: Layout::Stack,
        size: (1200, 1000),
        panels,
    };
    vec![
        Figure {
            stem: FIGURES[0],
            title: format!("Path following — {subject}"),
            legend: path_legend,
            layout: Layout::Path,
            size: (1600, 1000),
            panels: path_panels,
        },
        stack(
            FIGURES[1],
            format!("Tracking errors — {subject}"),
            error_panels,
        ),
        stack(
            FIGURES[2],
            format!("Control inputs — {subject}"),
            input_panels,
        ),
        stack(
            FIGURES[3],
            format!("Control inputs, zoomed ({zoom_what}) — {subject}"),
            zoom_panels,
        ),
    ]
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
}
