//! `cargo xtask plot-wiping`: the paper's Fig. 4, tip paths of the wiping simulator on the
//! surface for a few start configurations with 2% and 20% noise.

use std::path::Path;

use anyhow::Context;
use nullspace_kinematics::Chain;
use nullspace_sim::{generate_with, surface_basis, WipingConfig};
use plotters::prelude::*;

use crate::common::{write_atomic, Options};

/// One panel: its title and the tip paths (mm) of its episodes.
type Panel = (String, Vec<Vec<(f64, f64)>>);

/// Tip paths relative to each episode's wiping centre, in surface coordinates (mm).
fn paths(noise: f64, configs: usize, seed: u64) -> anyhow::Result<Vec<Vec<(f64, f64)>>> {
    let config = WipingConfig { noise, ..WipingConfig::default() };
    // One table-top surface, so both panels start from the same configurations.
    let sim = generate_with(&config, &Chain::iiwa7(), &[[0.0, 0.0, 1.0]], configs, seed, &|| {})
        .with_context(|| format!("simulating with {}% noise", 100.0 * noise))?;
    Ok(sim
        .episodes
        .iter()
        .map(|e| {
            let (e1, e2) = surface_basis(e.surface.normal);
            e.tip_path
                .iter()
                .map(|p| {
                    let d = [0, 1, 2].map(|i| p[i] - e.centre[i]);
                    let along = |b: [f64; 3]| 1e3 * (0..3).map(|i| b[i] * d[i]).sum::<f64>();
                    (along(e1), along(e2))
                })
                .collect()
        })
        .collect())
}

fn plot(svg: &mut String, panels: &[Panel], radius_mm: f64) -> anyhow::Result<()> {
    let root = SVGBackend::with_string(svg, (1000, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let areas = root.split_evenly((1, panels.len()));
    let lim = 1.35 * radius_mm;
    for (area, (title, eps)) in areas.iter().zip(panels) {
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(-lim..lim, -lim..lim)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .light_line_style(TRANSPARENT)
            .x_desc("tip - centre along e1 (mm)")
            .y_desc("tip - centre along e2 (mm)")
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let circle = (0..=200).map(|k| {
            let t = k as f64 * std::f64::consts::TAU / 200.0;
            (radius_mm * t.cos(), radius_mm * t.sin())
        });
        chart
            .draw_series(LineSeries::new(circle, BLACK.mix(0.35).stroke_width(1)))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        for (i, path) in eps.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(path.iter().copied(), color.stroke_width(2)))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            if let Some(&start) = path.first() {
                chart
                    .draw_series(std::iter::once(Circle::new(start, 4, color.filled())))
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
        }
    }
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// Runs `cargo xtask plot-wiping`.
pub fn run(o: &Options) -> anyhow::Result<()> {
    let configs = if o.quick { 2 } else { 4 };
    let radius_mm = 1e3 * WipingConfig::default().radius;
    let panels = vec![
        ("(a) 2% noise".to_owned(), paths(0.02, configs, o.seed)?),
        ("(b) 20% noise".to_owned(), paths(0.20, configs, o.seed)?),
    ];
    let mut svg = String::new();
    plot(&mut svg, &panels, radius_mm)?;
    let out = o.out.join("wiping.svg");
    write_atomic(&out, svg.as_bytes())?;
    let docs = Path::new("docs/figures/wiping.svg");
    write_atomic(docs, svg.as_bytes())?;
    println!(
        "wrote {} and {} ({configs} start configurations, 2% and 20% noise, seed {})",
        out.display(),
        docs.display(),
        o.seed
    );
    Ok(())
}
