//! `asv sim --compare --plot DIR` and `asv log plot FILE [-o DIR]` as real processes: the four
//! figures in both formats, valid PNGs of the expected size, SVGs with one line per law, and
//! clean failures for bad inputs.

mod common;
#[path = "common/long_log.rs"]
mod long_log;
#[path = "../recorder/tests/common/mod.rs"]
mod synthetic;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use asv_shared::messages::VesselState;
use common::{TempDir, instance, run_asv};

const FIGURES: [&str; 4] = [
    "fig3-path",
    "fig4-errors",
    "fig5-inputs",
    "fig6-inputs-zoom",
];
/// The laws' legend names and colours (as `#RRGGBB` in the SVG).
const LAWS: [(&str, &str); 4] = [
    ("MP-STSMC", "#D62728"),
    ("SM-MPC", "#FF7F0E"),
    ("STSMC", "#1F77B4"),
    ("MPC (lmpc)", "#2CA02C"),
];

fn size_of(figure: &str) -> (u32, u32) {
    if figure == "fig3-path" {
        (1600, 1000)
    } else {
        (1200, 1000)
    }
}

/// Checks the signature and IHDR, decodes the whole image and returns its RGB pixels.
fn check_png(path: &Path, (w, h): (u32, u32)) -> Vec<[u8; 3]> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{}: PNG signature",
        path.display()
    );
    assert_eq!(&bytes[12..16], b"IHDR", "{}: first chunk", path.display());
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    assert_eq!(
        (be(&bytes[16..20]), be(&bytes[20..24])),
        (w, h),
        "{}: IHDR size",
        path.display()
    );
    let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .expect("PNG header decodes");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("PNG image data decodes");
    assert_eq!(
        (info.width, info.height, info.color_type),
        (w, h, png::ColorType::Rgb)
    );
    buf[..info.buffer_size()]
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect()
}

fn rgb(hex: &str) -> [u8; 3] {
    let c = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).expect("hex colour");
    [c(1), c(3), c(5)]
}

/// The number of points of the longest SVG polyline stroked in `color`.
fn longest_polyline(svg: &str, color: &str) -> usize {
    svg.split("<polyline")
        .skip(1)
        .filter(|el| {
            el.split('>')
                .next()
                .is_some_and(|attrs| attrs.contains(&format!("stroke=\"{color}\"")))
        })
        .map(|el| {
            el.split("points=\"")
                .nth(1)
                .and_then(|p| p.split('"').next())
                .map_or(0, |p| p.split_whitespace().count())
        })
        .max()
        .unwrap_or(0)
}

fn check_svg(path: &Path, (w, h): (u32, u32)) -> String {
    let svg = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        svg.starts_with(&format!("<svg width=\"{w}\" height=\"{h}\"")),
        "{}: {}",
        path.display(),
        &svg[..svg.len().min(100)]
    );
    assert!(
        svg.trim_end().ends_with("</svg>"),
        "{}: not closed",
        path.display()
    );
    svg
}

fn lockstep_log(dir: &TempDir, name: &str) -> PathBuf {
    common::lockstep_log(dir.path(), &instance(name), "2", &[])
}

fn listed(stdout: &str) -> Vec<PathBuf> {
    stdout
        .lines()
        .filter(|l| l.ends_with(".png") || l.ends_with(".svg"))
        .map(PathBuf::from)
        .collect()
}

fn expected_files(dir: &Path) -> Vec<PathBuf> {
    FIGURES
        .iter()
        .flat_map(|f| [dir.join(format!("{f}.png")), dir.join(format!("{f}.svg"))])
        .collect()
}

fn assert_clean_failure(args: &[&str], code: i32, needle: &str) {
    let (status, _, stderr) = run_asv(args);
    assert_eq!(status.code(), Some(code), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    assert!(
        stderr.contains(needle),
        "{args:?}: expected {needle:?} in {stderr}"
    );
}

#[test]
fn sim_compare_plot_overlays_every_law_in_every_figure() {
    let tmp = TempDir::new("plot-sim");
    let dir = tmp.path().join("figures");
    let (status, stdout, stderr) =
        run_asv(&["sim", "--compare", "--plot", dir.to_str().expect("utf-8")]);
    assert!(status.success(), "{stderr}");
    assert!(
        stdout.contains("| metric |"),
        "the table is still printed: {stdout}"
    );
    assert_eq!(
        listed(&stdout),
        expected_files(&dir),
        "the files written are printed"
    );
    for fig in FIGURES {
        let size = size_of(fig);
        let pixels = check_png(&dir.join(format!("{fig}.png")), size);
        let svg = check_svg(&dir.join(format!("{fig}.svg")), size);
        for (label, color) in LAWS {
            // 40 s at 100 Hz: 4000 samples (2000 in the zoomed steady window).
            let min = if fig == "fig6-inputs-zoom" {
                1900
            } else {
                3900
            };
            let n = longest_polyline(&svg, color);
            assert!(
                n >= min,
                "{fig}.svg: {label} ({color}) has a line of only {n} points"
            );
            assert!(
                svg.contains(&format!(">\n{label}\n</text>")),
                "{fig}.svg: no legend entry {label}"
            );
            assert!(
                pixels.contains(&rgb(color)),
                "{fig}.png: no pixel of {label}'s colour {color}"
            );
        }
        // Axes and grid are drawn, and text (anti-aliased: many greys).
        assert!(
            pixels.contains(&[60, 60, 60]) && pixels.contains(&[205, 205, 205]),
            "{fig}.png: no axes or grid"
        );
        let mut colors = pixels.clone();
        colors.sort_unstable();
        colors.dedup();
        assert!(
            colors.len() > 30,
            "{fig}.png: only {} colours",
            colors.len()
        );
        assert!(
            svg.contains(">\nt (s)\n</text>"),
            "{fig}.svg: no time axis label"
        );
    }
    let path = std::fs::read_to_string(dir.join("fig3-path.svg")).expect("fig3");
    assert!(
        path.contains(">\nreference\n</text>")
            && path.contains(">\nx (m)\n</text>")
            && path.contains(">\nψ (rad)\n</text>")
    );
    let errors = std::fs::read_to_string(dir.join("fig4-errors.svg")).expect("fig4");
    assert!(errors.contains(">\ne_ψ (rad)\n</text>"));
    let zoom = std::fs::read_to_string(dir.join("fig6-inputs-zoom.svg")).expect("fig6");
    assert!(
        zoom.contains("t ≥ 20 s")
            && zoom.contains(">\nτ_u surge (N)\n</text>")
            && zoom.contains(">\nτ_r yaw (N·m)\n</text>")
    );
}

/// Whether the top `rows` of the image hold text: anti-aliased dark glyphs (the title) on white.
fn has_text_in_top_rows(pixels: &[[u8; 3]], width: u32, rows: u32) -> bool {
    let band = &pixels[..(width * rows) as usize];
    let dark = band.iter().filter(|p| p.iter().all(|&c| c < 100)).count();
    let mut greys: Vec<u8> = band
        .iter()
        .filter(|p| p[0] == p[1] && p[1] == p[2])
        .map(|p| p[0])
        .collect();
    greys.sort_unstable();
    greys.dedup();
    dark > 200 && greys.len() > 20
}

#[test]
fn sim_plot_pngs_have_text_from_the_embedded_font_and_json_stays_on_stdout() {
    let tmp = TempDir::new("plot-font");
    let dir = tmp.path().join("figs");
    // The old run-time font search is gone: its variable changes nothing.
    let out = Command::new(common::asv())
        .args([
            "sim",
            "--compare",
            "--json",
            "--duration",
            "5",
            "--plot",
            dir.to_str().expect("utf-8"),
        ])
        .env("ASV_PLOT_FONT", "none")
        .stdin(Stdio::null())
        .output()
        .expect("run asv");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&stdout).expect("stdout is only the JSON");
    assert!(
        json["controllers"]["mp-stsmc"]["stable"]
            .as_bool()
            .unwrap_or(false)
    );
    assert!(!stderr.contains("WARN"), "no font warning: {stderr}");
    assert_eq!(
        listed(&stderr),
        expected_files(&dir),
        "with --json the files are listed on stderr"
    );
    for fig in FIGURES {
        let (w, h) = size_of(fig);
        let pixels = check_png(&dir.join(format!("{fig}.png")), (w, h));
        assert!(
            has_text_in_top_rows(&pixels, w, 48),
            "{fig}.png: no title text"
        );
        assert!(
            pixels.contains(&rgb(LAWS[0].1)),
            "{fig}.png: the lines are drawn"
        );
        let svg = check_svg(&dir.join(format!("{fig}.svg")), (w, h));
        assert!(
            svg.contains(">\nMP-STSMC\n</text>") && svg.contains(">\nt (s)\n</text>"),
            "{fig}.svg keeps its text"
        );
        assert!(
            longest_polyline(&svg, LAWS[2].1) >= 200,
            "{fig}.svg: STSMC line"
        );
    }
}

#[test]
fn log_plot_of_a_lockstep_run() {
    let tmp = TempDir::new("plot-log");
    let log = lockstep_log(&tmp, "plot");
    let file = log.to_str().expect("utf-8");

    // Default directory: `<log stem>-plots/` beside the log.
    let (status, stdout, stderr) = run_asv(&["log", "plot", file]);
    assert!(status.success(), "{stderr}");
    let stem = log.file_stem().and_then(|s| s.to_str()).expect("stem");
    let default_dir = tmp.path().join(format!("{stem}-plots"));
    assert_eq!(listed(&stdout), expected_files(&default_dir));
    for fig in FIGURES {
        check_png(&default_dir.join(format!("{fig}.png")), size_of(fig));
        let svg = check_svg(&default_dir.join(format!("{fig}.svg")), size_of(fig));
        // 2 s at 100 Hz; the zoom of a run shorter than the steady window is its second half.
        let min = if fig == "fig6-inputs-zoom" { 95 } else { 195 };
        let n = longest_polyline(&svg, LAWS[0].1);
        assert!(
            n >= min,
            "{fig}.svg: the recorded law's line has {n} points"
        );
        assert!(
            svg.contains(">\nMP-STSMC\n</text>"),
            "{fig}.svg names the recorded law"
        );
        for (_, other) in &LAWS[1..] {
            assert_eq!(
                longest_polyline(&svg, other),
                0,
                "{fig}.svg: a log has one law"
            );
        }
    }
    let path = std::fs::read_to_string(default_dir.join("fig3-path.svg")).expect("fig3");
    assert!(
        path.contains(">\nreference\n</text>"),
        "the recorded reference is drawn"
    );
    let zoom = std::fs::read_to_string(default_dir.join("fig6-inputs-zoom.svg")).expect("fig6");
    assert!(
        zoom.contains("second half"),
        "the zoom says which window it shows"
    );

    // -o DIR, created with its parents.
    let dir = tmp.path().join("a/b/figures");
    let (status, stdout, stderr) =
        run_asv(&["log", "plot", file, "-o", dir.to_str().expect("utf-8")]);
    assert!(status.success(), "{stderr}");
    assert_eq!(listed(&stdout), expected_files(&dir));
    assert!(expected_files(&dir).iter().all(|p| p.is_file()));
}

/// A log of 300 states moving along a line, with no command or reference.
fn write_states_only_log(path: &Path) {
    let info = asv_recorder::RunInfo::new(&asv_shared::Config::paper(), 1);
    let mut w = asv_recorder::LogWriter::create(path, &info, 1.0).expect("create");
    for k in 0..300u64 {
        let t = k as f64 * 0.01;
        let s = VesselState {
            seq: k,
            t,
            eta: [0.1 * t, 0.05 * t, 0.2 * t],
            cmd_seq: u64::MAX,
            ..VesselState::default()
        };
        w.write_state(&s, 1_000 + k * 10_000_000, k * 10_000_000)
            .expect("state");
    }
    w.finish().expect("finish");
}

/// `asv log plot PATH -o OUT` succeeds and lists the eight figure files.
fn plot_log_into(path: &Path, out: &Path) {
    let (status, stdout, stderr) = run_asv(&[
        "log",
        "plot",
        path.to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
    ]);
    assert!(status.success(), "{stderr}");
    assert_eq!(listed(&stdout), expected_files(out));
}

#[test]
fn log_plot_replaces_a_symlinked_figure_and_never_writes_its_target() {
    let tmp = TempDir::new("plot-symlink");
    let path = tmp.path().join("states.mcap");
    write_states_only_log(&path);
    let out = tmp.path().join("out");
    std::fs::create_dir(&out).expect("out dir");
    // A file outside the figure directory, and figure names linking to it (one to a missing
    // file too, which must not be created).
    let outside = tmp.path().join("precious.txt");
    std::fs::write(&outside, b"keep me\n").expect("write");
    std::os::unix::fs::symlink(&outside, out.join("fig3-path.png")).expect("symlink");
    std::os::unix::fs::symlink(&outside, out.join("fig4-errors.svg")).expect("symlink");
    let dangling = tmp.path().join("created-through-a-link.svg");
    std::os::unix::fs::symlink(&dangling, out.join("fig5-inputs.svg")).expect("symlink");
    plot_log_into(&path, &out);
    assert_eq!(std::fs::read(&outside).expect("read"), b"keep me\n");
    assert!(
        !dangling.exists(),
        "a figure was written through a dangling link"
    );
    for f in expected_files(&out) {
        let meta = std::fs::symlink_metadata(&f).expect("figure");
        assert!(
            meta.file_type().is_file(),
            "{}: not a regular file",
            f.display()
        );
    }
    check_png(&out.join("fig3-path.png"), size_of("fig3-path"));
    check_svg(&out.join("fig4-errors.svg"), size_of("fig4-errors"));
    // Nothing else is left in the directory (no temporary file).
    let mut names: Vec<_> = std::fs::read_dir(&out)
        .expect("list")
        .map(|e| e.expect("entry").path())
        .collect();
    names.sort();
    let mut expected = expected_files(&out);
    expected.sort();
    assert_eq!(names, expected);
}

#[test]
fn log_plot_with_states_only() {
    // A log with states but no command or reference (e.g. the controller never ran): the path
    // figure has the vessel alone, the other figures are empty but written.
    let tmp = TempDir::new("plot-states-only");
    let path = tmp.path().join("states.mcap");
    write_states_only_log(&path);
    let out = tmp.path().join("out");
    plot_log_into(&path, &out);
    let svg = check_svg(&out.join("fig3-path.svg"), size_of("fig3-path"));
    assert!(svg.contains("no commands in the log"));
    assert!(!svg.contains(">\nreference\n</text>"));
    for fig in FIGURES {
        check_png(&out.join(format!("{fig}.png")), size_of(fig));
    }
}

#[test]
fn bad_inputs_fail_cleanly() {
    let tmp = TempDir::new("plot-bad");
    let p = |name: &str| tmp.path().join(name);
    let s = |p: &Path| p.to_str().expect("utf-8").to_owned();

    assert_clean_failure(&["log", "plot", &s(&p("missing.mcap"))], 1, "missing.mcap");
    std::fs::write(p("empty.mcap"), b"").expect("write");
    assert_clean_failure(&["log", "plot", &s(&p("empty.mcap"))], 1, "empty");
    std::fs::write(p("text.mcap"), b"this is not an MCAP file at all\n").expect("write");
    assert_clean_failure(&["log", "plot", &s(&p("text.mcap"))], 1, "not an MCAP");

    let logs = TempDir::new("plot-bad-log");
    let good = lockstep_log(&logs, "plotbad");
    let bytes = std::fs::read(&good).expect("read log");
    std::fs::write(p("cut.mcap"), &bytes[..bytes.len() / 2]).expect("write");
    assert_clean_failure(&["log", "plot", &s(&p("cut.mcap"))], 1, "truncated");

    // A valid log without states.
    let info = asv_recorder::RunInfo::new(&asv_shared::Config::paper(), 1);
    asv_recorder::LogWriter::create(&p("nostates.mcap"), &info, 1.0)
        .expect("create")
        .finish()
        .expect("finish");
    assert_clean_failure(
        &["log", "plot", &s(&p("nostates.mcap"))],
        1,
        "no /asv/state",
    );
    for stem in ["missing", "empty", "text", "cut", "nostates"] {
        assert!(
            !p(&format!("{stem}-plots")).exists(),
            "no figure directory for a bad log ({stem})"
        );
    }

    // -o: an existing file is a bad argument; a directory that cannot be created a failure.
    let good = s(&good);
    std::fs::write(p("a-file"), b"x").expect("write");
    assert_clean_failure(
        &["log", "plot", &good, "-o", &s(&p("a-file"))],
        2,
        "not a directory",
    );
    assert_clean_failure(
        &["log", "plot", &good, "-o", &s(&p("a-file/sub"))],
        1,
        "a-file/sub",
    );
    assert_clean_failure(
        &["sim", "--compare", "--plot", &s(&p("a-file/sub"))],
        1,
        "a-file/sub",
    );

    // Arguments: clap's usage errors.
    assert_clean_failure(&["log", "plot"], 2, "FILE");
    assert_clean_failure(&["sim", "--plot"], 2, "DIR");
}

/// Not a test: the writer of the long logs ([`long_log`]).
#[test]
#[ignore = "helper: writes the log ASV_TEST_LONG_LOG names"]
fn write_long_log() {
    long_log::write_if_asked();
}

/// A log of 10^6 ticks (240 MB; the old plot held it whole, 1.16 GB) plotted within 64 MiB:
/// each time curve reduced to 4800 time buckets of at most 4 points, the x–y path to at most
/// 2^16 points.
#[test]
fn a_long_log_is_plotted_in_bounded_memory() {
    let ticks = 1_000_000;
    let dir = synthetic::Scratch::new("plot-long");
    let path = long_log::write(&dir, ticks);
    let out = dir.path("figures");
    let (stdout, rss_kib, secs) = long_log::asv_child(&[
        "log".as_ref(),
        "plot".as_ref(),
        path.as_os_str(),
        "-o".as_ref(),
        out.as_os_str(),
    ]);
    assert_eq!(listed(&stdout), expected_files(&out));
    let buckets = asv::log::plot::BUCKETS;
    for fig in FIGURES {
        check_png(&out.join(format!("{fig}.png")), size_of(fig));
        let svg = check_svg(&out.join(format!("{fig}.svg")), size_of(fig));
        let n = longest_polyline(&svg, LAWS[0].1);
        let most = if fig == "fig3-path" {
            1 << 16
        } else {
            4 * buckets
        };
        // The zoom window covers all but the first 20 s of 10^4 s: most of its buckets.
        assert!(
            n >= buckets && n <= most,
            "{fig}.svg: the law's line has {n} points"
        );
    }
    println!("10^6 ticks: asv log plot {rss_kib} KiB peak, {secs:.2} s");
    assert!(
        rss_kib <= 64 * 1024,
        "asv log plot of 10^6 ticks peaked at {rss_kib} KiB"
    );
}
