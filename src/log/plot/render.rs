//! Rendering: the figure model drawn with plotters into an SVG string or an RGB bitmap encoded
//! as PNG, with the one embedded font.

use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::figure::{Figure, Layout, LegendEntry, Panel};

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
    // Mode and law changes: a thin grey line across the panel, its label at the top.
    let mark_color = RGBColor(120, 120, 120);
    for (t, label) in &p.marks {
        let line = [(*t, y0), (*t, y1)];
        let style = Color::stroke_width(&mark_color, 1);
        chart.draw_series(DashedLineSeries::new(line, 4, 4, style))?;
        let text_style = TextStyle::from((FONT, 14).into_font()).color(&mark_color);
        chart.draw_series(std::iter::once(Text::new(
            label.clone(),
            (*t, y1),
            text_style,
        )))?;
    }
    for c in &p.curves {
        let style = Color::stroke_width(&c.color, 2);
        for line in &c.polylines {
            if c.dashed {
                chart.draw_series(DashedLineSeries::new(line.iter().copied(), 9, 6, style))?;
            } else {
                chart.draw_series(LineSeries::new(line.iter().copied(), style))?;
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

/// Registers the embedded DejaVu Sans as the `sans-serif` face, once per process.
fn font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
                .map_err(|_| "the embedded font does not load".to_owned())
        })
        .clone()
}

/// The figure as an SVG document.
pub(super) fn svg(fig: &Figure) -> Result<String, String> {
    font()?;
    let mut out = String::new();
    {
        let backend = SVGBackend::with_string(&mut out, fig.size);
        draw_figure(&backend.into_drawing_area(), fig).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// The figure as a PNG file (8-bit RGB).
pub(super) fn png(fig: &Figure) -> Result<Vec<u8>, String> {
    font()?;
    let (w, h) = fig.size;
    let mut rgb = vec![255u8; w as usize * h as usize * 3];
    {
        let backend = BitMapBackend::with_buffer(&mut rgb, fig.size);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_font_has_every_character_of_the_labels() {
        use ab_glyph::Font;
        let face = ab_glyph::FontRef::try_from_slice(dejavu::sans::regular()).expect("a font");
        for c in "AZaz09.-()ψτ_·≥—η".chars() {
            assert_ne!(face.glyph_id(c).0, 0, "no glyph for {c:?}");
        }
        assert!(font().is_ok());
    }

    #[test]
    fn tick_labels() {
        assert_eq!(tick_label(0.2, 0.0, 1.0), "0.2");
        assert_eq!(tick_label(-0.0, -1.0, 1.0), "0");
        assert_eq!(tick_label(20.0, 0.0, 40.0), "20");
        assert_eq!(tick_label(5.0125, 5.0, 5.03), "5.0125");
    }
}
