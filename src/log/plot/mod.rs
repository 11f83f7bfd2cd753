//! The paper's figures (Figs. 3–6) as PNG and SVG: path following, tracking errors, control
//! inputs and a zoom on the steady-state control inputs, from an MCAP log (`asv log plot`) or
//! from in-process simulations with every law overlaid (`asv sim --compare --plot DIR`).
//!
//! By idea: [`data`] is what is plotted (a log's last plant run, read in two streaming passes,
//! or the simulated runs), `reduce` the min/max decimation by time bucket (and the thinning of
//! the x–y path) that keeps a long series to a bounded number of points, `figure` the figure
//! model (panels, curves, axes, titles, legends), `render` the drawing with
//! `plotters` into SVG and PNG. No system library is needed: PNG text is rasterised by ab_glyph
//! from DejaVu Sans, embedded in the binary (the `dejavu` crate), so every figure has text;
//! SVG text is left to the viewer.

use std::path::{Path, PathBuf};

use asv_shared::DaemonError;

use crate::sim::SimRun;

pub mod data;
mod figure;
mod reduce;
mod render;

pub use data::{BUCKETS, CurveBuilder, Curves, LawSeries, PlotData, Sample, law_color, law_label};

/// The figures, as file stems (each is written as `.png` and `.svg`), in the paper's order.
pub const FIGURES: [&str; 4] = [
    "fig3-path",
    "fig4-errors",
    "fig5-inputs",
    "fig6-inputs-zoom",
];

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

/// Writes `bytes` as `path` without following a symlink there: into a new file beside it,
/// then renamed over the name (a rename replaces a link, never its target). The temporary file
/// is removed on failure.
fn replace_file(path: &Path, bytes: &[u8]) -> Result<(), DaemonError> {
    use std::io::Write;
    let name = path
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let written = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .and_then(|mut f| f.write_all(bytes))
        .and_then(|()| std::fs::rename(&tmp, path));
    written.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        DaemonError::io(format!("writing {}", path.display()), e)
    })
}

/// Draws the four figures of `data` into `dir` (created if needed) as PNG and SVG and returns
/// the files written. A figure's name that is a symlink is replaced by the figure; its target
/// is never written.
pub fn write_figures(data: &PlotData, dir: &Path) -> Result<Vec<PathBuf>, DaemonError> {
    prepare_dir(dir)?;
    let mut written = Vec::with_capacity(2 * FIGURES.len());
    for fig in figure::build_figures(data) {
        let failed = |fmt: &str, e: String| DaemonError::Render {
            figure: format!("{}.{fmt}", fig.stem),
            source: e.into(),
        };
        let png_bytes = render::png(&fig).map_err(|e| failed("png", e))?;
        let svg_text = render::svg(&fig).map_err(|e| failed("svg", e))?;
        for (ext, bytes) in [("png", png_bytes.as_slice()), ("svg", svg_text.as_bytes())] {
            let path = dir.join(format!("{}.{ext}", fig.stem));
            replace_file(&path, bytes)?;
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

/// `asv log plot FILE... [-o DIR]`: the figures of one log, or of the files of one run, read
/// message by message (memory does not grow with the log: see [`PlotData::of_files`]).
pub fn log_plot(files: &[PathBuf], out: Option<&Path>) -> Result<(), DaemonError> {
    let order = crate::log::inputs::run_files(files)?;
    let subject = crate::log::inputs::subject(&order);
    let data = PlotData::of_files(&subject, &order)?;
    let first = order
        .first()
        .map_or_else(|| Path::new("log"), PathBuf::as_path);
    let dir = out.map_or_else(|| default_out_dir(first), Path::to_path_buf);
    let files = write_figures(&data, &dir)?;
    print_written(&files, false);
    Ok(())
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
