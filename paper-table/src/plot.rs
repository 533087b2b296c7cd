//! PNG plots with plotters' bitmap backend. Text is drawn by the pure-Rust
//! ab_glyph renderer from a font compiled into the binary (DejaVu Sans,
//! assets/), so nothing depends on fontconfig or on fonts being installed.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::table::Row;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the embedded font as "sans-serif" (once).
pub fn init_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if register_font("sans-serif", FontStyle::Normal, FONT).is_err() {
            eprintln!("paper-table: could not load the embedded font; plots will lack text");
        }
    });
}

/// t, e1, e2 of a series CSV (`t,e1,e2,tau1,tau2,law`), every `stride`-th row.
pub fn read_series(path: &Path, stride: usize) -> Result<Series> {
    let text = std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().skip(1).enumerate() {
        if i % stride.max(1) != 0 {
            continue;
        }
        let mut it = line.split(',');
        let mut next = || -> Option<f64> { it.next()?.parse().ok() };
        if let (Some(t), Some(e1), Some(e2)) = (next(), next(), next()) {
            out.push((t, e1, e2));
        }
    }
    Ok(out)
}

const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn sym_range(v: impl Iterator<Item = f64>) -> f64 {
    let m = v.fold(
        0.0f64,
        |a, x| if x.is_finite() { a.max(x.abs()) } else { a },
    );
    if m > 0.0 {
        m * 1.08
    } else {
        1e-6
    }
}

/// (t, e1, e2) samples of one run.
pub type Series = Vec<(f64, f64, f64)>;

/// e1 and e2 over time, one panel each, for one or more laws.
pub fn errors_png(path: &Path, title: &str, series: &[(String, Series)]) -> Result<()> {
    let root = BitMapBackend::new(path, (1100, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let (top, rest) = root.split_vertically(40);
    top.draw(&Text::new(
        title.to_string(),
        (20, 10),
        ("sans-serif", 20).into_font(),
    ))
    .map_err(|e| anyhow!("{e}"))?;
    let panels = rest.split_evenly((2, 1));
    let t_max = series
        .iter()
        .flat_map(|(_, s)| s.last().map(|r| r.0))
        .fold(0.0f64, f64::max)
        .max(1e-3);
    for (j, area) in panels.iter().enumerate() {
        let get = |r: &(f64, f64, f64)| if j == 0 { r.1 } else { r.2 };
        let y = sym_range(series.iter().flat_map(|(_, s)| s.iter().map(get)));
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..t_max, -y..y)
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc(format!("e{} [rad]", j + 1))
            .y_label_formatter(&|v| {
                if v.abs() < y * 1e-9 {
                    "0".to_string()
                } else {
                    format!("{v:.1e}")
                }
            })
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for (i, (name, s)) in series.iter().enumerate() {
            let c = color(i);
            chart
                .draw_series(LineSeries::new(
                    s.iter().map(|r| (r.0, get(r))),
                    c.stroke_width(1),
                ))
                .map_err(|e| anyhow!("{e}"))?
                .label(name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Bars of I1, I2, residual I1, residual I2 per law, log scale.
pub fn bars_png(path: &Path, title: &str, rows: &[&Row]) -> Result<()> {
    let root = BitMapBackend::new(path, (1300, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let vals = |r: &Row| [r.i1, r.i2, r.residual_i1, r.residual_i2];
    let pos: Vec<f64> = rows
        .iter()
        .flat_map(|r| vals(r))
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let lo = pos.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = pos.iter().cloned().fold(0.0f64, f64::max);
    let (lo, hi) = if pos.is_empty() {
        (1e-12, 1.0)
    } else {
        (
            10f64.powf(lo.log10().floor()),
            10f64.powf(hi.log10().ceil()),
        )
    };
    let n = rows.len().max(1);
    // a run that fell back is marked: its figures are not its law's alone
    let names: Vec<String> = rows
        .iter()
        .map(|r| {
            if r.clean {
                r.controller.clone()
            } else {
                format!("{}*", r.controller)
            }
        })
        .collect();
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), (lo..hi).log_scale())
        .map_err(|e| anyhow!("{e}"))?;
    let fmt_x = |x: &f64| {
        let i = x.round();
        if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
            names[i as usize].clone()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n + 1)
        .x_label_formatter(&fmt_x)
        .y_desc("mean-square error [rad²]")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    let labels = ["I1", "I2", "residual I1", "residual I2"];
    let w = 0.8 / 4.0;
    for (k, label) in labels.iter().enumerate() {
        let c = color(k);
        chart
            .draw_series(rows.iter().enumerate().filter_map(|(i, r)| {
                let v = vals(r)[k];
                (v.is_finite() && v > 0.0).then(|| {
                    let x0 = i as f64 - 0.4 + k as f64 * w;
                    Rectangle::new([(x0, lo), (x0 + w * 0.92, v)], c.filled())
                })
            }))
            .map_err(|e| anyhow!("{e}"))?
            .label(*label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// File-name form of a horizon: 5 -> "T5", 2.5 -> "T2.5".
pub fn t_tag(t: f64) -> String {
    format!("T{t}")
}

pub fn png(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.png"))
}
