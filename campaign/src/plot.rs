//! One PNG per scenario: each law's I1 + I2, median (bar) and worst seed
//! (mark), log scale, in rank order. Text is drawn from a font compiled into
//! the binary (paper-table's DejaVu Sans), so nothing needs fontconfig.

use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::metrics::Aggregate;

static FONT: &[u8] = include_bytes!("../../paper-table/assets/DejaVuSans.ttf");

fn init_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if register_font("sans-serif", FontStyle::Normal, FONT).is_err() {
            eprintln!("campaign: could not load the embedded font; plots will lack text");
        }
    });
}

/// A scenario name as a file name ("nominal+20%" -> "nominal_plus20pct").
pub fn file_name(name: &str) -> String {
    name.replace('+', "_plus")
        .replace('%', "pct")
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

pub fn ranking_png(path: &Path, name: &str, about: &str, rows: &[&Aggregate]) -> Result<()> {
    init_font();
    let root = BitMapBackend::new(path, (1300, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let vals: Vec<f64> = rows
        .iter()
        .flat_map(|r| [r.median_score, r.worst_score])
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let (lo, hi) = if vals.is_empty() {
        (1e-12, 1.0)
    } else {
        let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().cloned().fold(0.0f64, f64::max);
        (
            10f64.powf(lo.log10().floor()),
            10f64.powf(hi.log10().ceil()),
        )
    };
    let n = rows.len().max(1);
    let names: Vec<String> = rows.iter().map(|r| r.law.clone()).collect();
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("{name}: {about}"), ("sans-serif", 20))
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
        .y_desc("I1 + I2 [rad²]")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    let blue = RGBColor(31, 119, 180);
    let red = RGBColor(214, 39, 40);
    chart
        .draw_series(rows.iter().enumerate().filter_map(|(i, r)| {
            let v = r.median_score;
            (v.is_finite() && v > 0.0)
                .then(|| Rectangle::new([(i as f64 - 0.3, lo), (i as f64 + 0.3, v)], blue.filled()))
        }))
        .map_err(|e| anyhow!("{e}"))?
        .label("median over seeds")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], blue.filled()));
    chart
        .draw_series(rows.iter().enumerate().filter_map(|(i, r)| {
            let v = r.worst_score;
            (v.is_finite() && v > 0.0).then(|| Cross::new((i as f64, v), 7, red.stroke_width(2)))
        }))
        .map_err(|e| anyhow!("{e}"))?
        .label("worst seed")
        .legend(move |(x, y)| Cross::new((x + 6, y), 5, red.stroke_width(2)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn scenario_names_become_file_names() {
        assert_eq!(super::file_name("nominal+20%"), "nominal_plus20pct");
        assert_eq!(super::file_name("nominal-20%"), "nominal-20pct");
        assert_eq!(super::file_name("payload step"), "payload_step");
    }
}
