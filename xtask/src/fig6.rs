//! `cargo xtask reproduce-fig6`: LWCPL errors against the policy noise (the paper's
//! Fig. 6): 25 configurations, 12 orientations, 11 noise levels 0..20%, the Table II
//! protocol otherwise (held-out orientations, AL-Newton constraints).

use plotters::prelude::*;
use serde::Serialize;

use crate::common::{write_atomic, write_json, write_markdown, MeanStd};
use crate::plot::{draw_legend, plot_err, swatch};
use crate::table2::{aggregate, run_trials, Args, Protocol};

/// A metric of a point, its name and colour.
type Series = (&'static str, fn(&Point) -> MeanStd, RGBColor);

#[derive(Debug, Serialize)]
struct Point {
    noise: f64,
    method: &'static str,
    nupe: MeanStd,
    ncpe: MeanStd,
    ncce: MeanStd,
    /// nUPE of `pî = N pi` on the same test data: the floor left by the directions no
    /// training orientation lets through (the same for both methods).
    nupe_floor: MeanStd,
}

/// Runs the noise sweep.
pub fn run(a: &Args) -> anyhow::Result<()> {
    let o = &a.options;
    let (mut protocol, trials) = if o.quick {
        (Protocol::quick(), a.trials.unwrap_or(1))
    } else {
        (Protocol::paper(), a.trials.unwrap_or(100))
    };
    if let Some(c) = a.configs {
        protocol.configs = c;
    }
    let nc = 12;
    let mut points = Vec::new();
    for level in 0..=10 {
        let noise = 0.02 * level as f64;
        let seed = crate::common::derive_seed(o.seed, 600 + level);
        let label = format!("noise {:.0}%", 100.0 * noise);
        let t = run_trials(&[nc], trials, |_| noise, protocol, a.learner(), seed, &label)?;
        let floor = MeanStd::of(&t.iter().map(|t| t.nupe_null_space_only).collect::<Vec<_>>());
        for r in aggregate(&t, &[nc]) {
            points.push(Point {
                noise,
                method: r.method,
                nupe: r.nupe,
                ncpe: r.ncpe,
                ncce: r.ncce,
                nupe_floor: floor,
            });
        }
    }
    let mut md = format!(
        "## Fig. 6: policy errors against noise (Nc = 12, {} configurations x {} points, {trials} trials per level; units 1e-3)\n\n| noise | LWCPL nUPE | LWCPL nCPE | LWCPL nCCE | LWCCL nUPE | LWCCL nCPE | LWCCL nCCE | nUPE of N pi (floor) |\n|---|---|---|---|---|---|---|---|\n",
        protocol.configs, protocol.points
    );
    let f = |m: MeanStd| format!("{:.1} ± {:.1}", 1e3 * m.mean, 1e3 * m.std);
    for pair in points.chunks(2) {
        let (ccl, cpl) = (&pair[0], &pair[1]);
        md.push_str(&format!(
            "| {:.0}% | {} | {} | {} | {} | {} | {} | {} |\n",
            100.0 * cpl.noise,
            f(cpl.nupe),
            f(cpl.ncpe),
            f(cpl.ncce),
            f(ccl.nupe),
            f(ccl.ncpe),
            f(ccl.ncce),
            f(cpl.nupe_floor)
        ));
    }
    let name = if o.quick { "fig6_quick" } else { "fig6" };
    write_json(&o.out, name, &points)?;
    let mut svg = String::new();
    plot(&mut svg, &points)?;
    write_atomic(&o.out.join(format!("{name}.svg")), svg.as_bytes())?;
    write_markdown(&o.out, name, &md)?;
    Ok(())
}

fn plot(svg: &mut String, points: &[Point]) -> anyhow::Result<()> {
    let root = SVGBackend::with_string(svg, (720, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("LWCPL errors vs policy noise (Nc = 12)", ("sans-serif", 18))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5f64..20.5f64, (1e-4f64..10f64).log_scale())
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("noise (% of the noise-free value)")
        .y_desc("normalised error")
        .draw()
        .map_err(plot_err)?;
    let series: [Series; 3] =
        [("nUPE", |p| p.nupe, RED), ("nCPE", |p| p.ncpe, BLUE), ("nCCE", |p| p.ncce, GREEN)];
    for (name, get, colour) in series {
        let pts: Vec<(f64, f64)> = points
            .iter()
            .filter(|p| p.method == "lwcpl")
            .map(|p| (100.0 * p.noise, get(p).mean.max(1e-4)))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
            .map_err(plot_err)?
            .label(name)
            .legend(swatch(colour.stroke_width(2), 18));
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
            .map_err(plot_err)?;
        // Mean ± std as vertical bars (clipped at the axis floor).
        for p in points.iter().filter(|p| p.method == "lwcpl") {
            let m = get(p);
            let lo = (m.mean - m.std).max(1e-4);
            let hi = (m.mean + m.std).max(1e-4);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(100.0 * p.noise, lo), (100.0 * p.noise, hi)],
                    colour.stroke_width(1),
                )))
                .map_err(plot_err)?;
        }
    }
    let floor: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.method == "lwcpl")
        .map(|p| (100.0 * p.noise, p.nupe_floor.mean.max(1e-4)))
        .collect();
    let grey = RGBColor(120, 120, 120);
    chart
        .draw_series(DashedLineSeries::new(floor, 6, 4, grey.stroke_width(1)))
        .map_err(plot_err)?
        .label("nUPE of N pi (floor)")
        .legend(swatch(grey.stroke_width(1), 18));
    draw_legend(&mut chart)?;
    root.present().map_err(plot_err)?;
    Ok(())
}
