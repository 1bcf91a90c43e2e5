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

#[derive(Debug, Serialize, serde::Deserialize)]
struct Point {
    noise: f64,
    method: String,
    nupe: MeanStd,
    ncpe: MeanStd,
    ncce: MeanStd,
    /// nUPE of `pî = N pi` on the same test data: the exact-recovery reference (the score
    /// of recovering what each sample shows and nothing in the blocked directions; not a
    /// bound, docs/policy.md). The same for both methods.
    #[serde(alias = "nupe_floor")]
    nupe_reference: MeanStd,
}

/// The metrics whose trend against noise is reported.
type Metric = (&'static str, fn(&Point) -> MeanStd);

const METRICS: [Metric; 3] = [("nUPE", |p| p.nupe), ("nCPE", |p| p.ncpe), ("nCCE", |p| p.ncce)];

/// A least-squares line through `(x, y)` and how far its slope stands out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trend {
    /// Slope.
    pub slope: f64,
    /// Slope over its standard error, estimated from the residuals about the line.
    pub t: f64,
    /// Mean of `y`.
    pub mean: f64,
}

impl Trend {
    /// The fitted change over an `x` range of `span`, relative to the mean.
    pub fn relative_change(&self, span: f64) -> f64 {
        self.slope * span / self.mean
    }
}

/// Ordinary least-squares trend of `y` against `x` (at least three points).
pub fn trend(x: &[f64], y: &[f64]) -> Trend {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let slope = sxy / sxx;
    let residual: f64 =
        x.iter().zip(y).map(|(a, b)| (b - my - slope * (a - mx)).powi(2)).sum::<f64>();
    let se = (residual / (n - 2.0) / sxx).sqrt();
    Trend { slope, t: slope / se, mean: my }
}

fn trend_of(points: &[Point], method: &str, get: fn(&Point) -> MeanStd) -> Trend {
    let (x, y): (Vec<f64>, Vec<f64>) =
        points.iter().filter(|p| p.method == method).map(|p| (p.noise, get(p).mean)).unzip();
    trend(&x, &y)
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
        let reference = MeanStd::of(&t.iter().map(|t| t.nupe_null_space_only).collect::<Vec<_>>());
        for r in aggregate(&t, &[nc]) {
            points.push(Point {
                noise,
                method: r.method.to_string(),
                nupe: r.nupe,
                ncpe: r.ncpe,
                ncce: r.ncce,
                nupe_reference: reference,
            });
        }
    }
    let mut md = format!(
        "## Fig. 6: policy errors against noise (Nc = 12, {} configurations x {} points, {trials} trials per level; units 1e-3)\n\n| noise | LWCPL nUPE | LWCPL nCPE | LWCPL nCCE | LWCCL nUPE | LWCCL nCPE | LWCCL nCCE | nUPE of N pi (reference) |\n|---|---|---|---|---|---|---|---|\n",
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
            f(cpl.nupe_reference)
        ));
    }
    md.push_str("\nTrend of the means against noise (least-squares slope, its t-statistic over the residual scatter of the 11 means, and the fitted change from 0% to 20% relative to the mean); |t| > 3.25 is a trend at the 1% level:\n\n| method | metric | slope | t | change 0-20% |\n|---|---|---|---|---|\n");
    for method in ["lwcpl", "lwccl"] {
        for (metric, get) in METRICS {
            let t = trend_of(&points, method, get);
            md.push_str(&format!(
                "| {method} | {metric} | {:.4} | {:.2} | {:+.0}% |\n",
                t.slope,
                t.t,
                100.0 * t.relative_change(0.2)
            ));
        }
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
    let reference: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.method == "lwcpl")
        .map(|p| (100.0 * p.noise, p.nupe_reference.mean.max(1e-4)))
        .collect();
    let grey = RGBColor(120, 120, 120);
    chart
        .draw_series(DashedLineSeries::new(reference, 6, 4, grey.stroke_width(1)))
        .map_err(plot_err)?
        .label("nUPE of N pi (reference)")
        .legend(swatch(grey.stroke_width(1), 18));
    draw_legend(&mut chart)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clear_trend_is_flagged_and_scatter_is_not() {
        let x: Vec<f64> = (0..=10).map(|l| 0.02 * l as f64).collect();
        // Alternating scatter of +-0.01 around 0.5: no trend.
        let flat: Vec<f64> =
            (0..=10).map(|l| 0.5 + if l % 2 == 0 { 0.01 } else { -0.01 }).collect();
        assert!(trend(&x, &flat).t.abs() < 1.0, "{:?}", trend(&x, &flat));
        // 20% rise over the range with the same scatter: a trend.
        let rising: Vec<f64> = x.iter().zip(&flat).map(|(x, y)| y + 0.5 * x).collect();
        let t = trend(&x, &rising);
        assert!(t.t > 3.25 && (t.relative_change(0.2) - 0.2).abs() < 0.02, "{t:?}");
    }

    /// The claim of `docs/policy.md` on the committed Fig. 6 run: nUPE has no trend with
    /// noise (not significant at the 1% level, and under 5% over the range), while LWCPL's
    /// nCPE does rise (the paper's "no trend" does not hold for it on our data).
    #[test]
    fn committed_fig6_has_no_nupe_trend_and_a_rising_ncpe() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/results/fig6.json");
        let text = std::fs::read_to_string(path).expect("docs/results/fig6.json");
        let points: Vec<Point> = serde_json::from_str(&text).expect("fig6.json");
        assert_eq!(points.len(), 22);
        for method in ["lwcpl", "lwccl"] {
            let t = trend_of(&points, method, |p| p.nupe);
            assert!(
                t.t.abs() < 3.25 && t.relative_change(0.2).abs() < 0.05,
                "{method} nUPE: {t:?}"
            );
        }
        let t = trend_of(&points, "lwcpl", |p| p.ncpe);
        assert!(t.t > 3.25, "lwcpl nCPE: {t:?}");
    }
}
