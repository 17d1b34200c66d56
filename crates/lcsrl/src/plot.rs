//! Learning-curve pictures (PNG, plotters' bitmap backend with a TTF font found at run time).

use std::path::Path;

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;

/// One curve: points (minutes of data, success rate) with an optional [lo, hi] band.
pub struct Curve {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub band: Option<Vec<(f64, f64, f64)>>,
}

const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers a sans-serif font for plotters' `ab_glyph` text (once per process).
pub fn register_font() -> Result<()> {
    use std::sync::OnceLock;
    static DONE: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                return plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                    .map_err(|_| format!("{p} is not a usable font"));
            }
        }
        Err(format!(
            "no font found (looked for {}); run scripts/setup.sh (installs fonts-dejavu-core)",
            FONT_PATHS.join(", ")
        ))
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// The series' labels in a framed box at `pos`.
fn legend<'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, CT>,
    pos: SeriesLabelPosition,
) -> Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .position(pos)
        .draw()?;
    Ok(())
}

/// The x axis's end: the curves' largest minutes of data (at least 1) plus 2%.
fn minutes_axis_end(curves: &[Curve]) -> f64 {
    curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .fold(1.0_f64, f64::max)
        * 1.02
}

/// Success rate (%) against minutes of data, one line (and band) per curve.
pub fn success_curves(path: &Path, title: &str, curves: &[Curve]) -> Result<()> {
    register_font()?;
    let x_max = minutes_axis_end(curves);
    let tmp = path.with_extension("tmp.png");
    {
        let root = BitMapBackend::new(&tmp, (900, 560)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..x_max, 0.0..100.0)?;
        chart
            .configure_mesh()
            .x_desc("minutes of data")
            .y_desc("success rate (%)")
            .label_style(("sans-serif", 15))
            .draw()?;
        for (i, c) in curves.iter().enumerate() {
            let col = COLOURS[i % COLOURS.len()];
            if let Some(band) = &c.band {
                let mut poly: Vec<(f64, f64)> =
                    band.iter().map(|&(x, lo, _)| (x, 100.0 * lo)).collect();
                poly.extend(band.iter().rev().map(|&(x, _, hi)| (x, 100.0 * hi)));
                chart.draw_series(std::iter::once(Polygon::new(poly, col.mix(0.18).filled())))?;
            }
            chart
                .draw_series(LineSeries::new(
                    c.points.iter().map(|&(x, y)| (x, 100.0 * y)),
                    col.stroke_width(2),
                ))?
                .label(c.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2))
                });
            chart.draw_series(
                c.points
                    .iter()
                    .map(|&(x, y)| Circle::new((x, 100.0 * y), 3, col.filled())),
            )?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        root.present()?;
    }
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Any metric (`y_desc`, unscaled) against minutes of data, one line per curve; the y range
/// is the data's, symmetric-log scaled when `symlog` (for KL-like values over many decades).
pub fn metric_curves(
    path: &Path,
    title: &str,
    y_desc: &str,
    curves: &[Curve],
    symlog: bool,
) -> Result<()> {
    register_font()?;
    let tr = |y: f64| {
        if symlog {
            y.signum() * (1.0 + y.abs()).log10()
        } else {
            y
        }
    };
    let ys = curves.iter().flat_map(|c| c.points.iter().map(|p| tr(p.1)));
    let (mut lo, mut hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
        (a.min(y), b.max(y))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return Err(anyhow!("{y_desc}: no finite values to draw"));
    }
    if hi - lo < 1e-12 {
        (lo, hi) = (lo - 0.5, hi + 0.5);
    }
    let pad = 0.05 * (hi - lo);
    let x_max = minutes_axis_end(curves);
    let tmp = path.with_extension("tmp.png");
    {
        let root = BitMapBackend::new(&tmp, (900, 560)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))?;
        let y_label = if symlog {
            format!("sign·log10(1 + |{y_desc}|)")
        } else {
            y_desc.to_string()
        };
        chart
            .configure_mesh()
            .x_desc("minutes of data")
            .y_desc(y_label)
            .label_style(("sans-serif", 15))
            .draw()?;
        for (i, c) in curves.iter().enumerate() {
            let col = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(
                    c.points.iter().map(|&(x, y)| (x, tr(y))),
                    col.stroke_width(2),
                ))?
                .label(c.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2))
                });
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        root.present()?;
    }
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// One method's points on a front: (planning ms per step, mean success, 95% half-width,
/// budget label), in budget order.
pub struct FrontSeries {
    pub label: String,
    pub points: Vec<(f64, f64, f64, String)>,
}

/// The power of ten at or below (`f64::floor`) or above (`f64::ceil`) `x > 0`.
fn decade(x: f64, round: fn(f64) -> f64) -> f64 {
    10f64.powf(round(x.log10()))
}

/// 1, 2 and 5 times the powers of ten from the decade of `lo` to that of `hi`.
fn ticks_125(lo: f64, hi: f64) -> Vec<f64> {
    let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    (a..=b)
        .flat_map(|e| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(e)))
        .filter(|&t| t <= 10f64.powi(b) * 1.0001)
        .collect()
}

/// Success rate (%) against the planner's CPU per step (ms, log axis), one line with 95%
/// error bars per method, each point labelled with its budget (H5, N100).
pub fn front(path: &Path, task: &str, series: &[FrontSeries]) -> Result<()> {
    register_font()?;
    let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let (lo, hi) = xs.fold((f64::INFINITY, 0.0_f64), |(l, h), x| (l.min(x), h.max(x)));
    anyhow::ensure!(
        lo.is_finite() && lo > 0.0,
        "front {task}: no positive planning time"
    );
    let tmp = path.with_extension("tmp.png");
    {
        let root = BitMapBackend::new(&tmp, (900, 560)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{task}: success against planning time per step"),
                ("sans-serif", 22),
            )
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(56)
            // Whole decades, ticks at 1, 2 and 5 times each power of ten.
            .build_cartesian_2d(
                (decade(lo / 1.2, f64::floor)..decade(hi * 1.2, f64::ceil))
                    .log_scale()
                    .with_key_points(ticks_125(lo / 1.2, hi * 1.2)),
                0.0..100.0,
            )?;
        chart
            .configure_mesh()
            .x_label_formatter(&|x| format!("{x}"))
            .x_desc("planner CPU per closed-loop step (ms, log scale)")
            .y_desc("success rate on 1000 goals (%)")
            .label_style(("sans-serif", 15))
            .draw()?;
        for (i, s) in series.iter().enumerate() {
            let col = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().map(|p| (p.0, 100.0 * p.1)),
                    col.stroke_width(2),
                ))?
                .label(s.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2))
                });
            // The 95% intervals as vertical bars, the means as dots.
            chart.draw_series(s.points.iter().map(|p| {
                PathElement::new(
                    vec![(p.0, 100.0 * (p.1 - p.2)), (p.0, 100.0 * (p.1 + p.2))],
                    col.stroke_width(2),
                )
            }))?;
            chart.draw_series(
                s.points
                    .iter()
                    .map(|p| Circle::new((p.0, 100.0 * p.1), 4, col.filled())),
            )?;
            chart.draw_series(s.points.iter().map(|p| {
                Text::new(
                    p.3.clone(),
                    (p.0, (100.0 * p.1 + 2.5).min(98.0)),
                    ("sans-serif", 13).into_font().color(&col),
                )
            }))?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        root.present()?;
    }
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
