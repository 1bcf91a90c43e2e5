//! `cargo xtask reproduce-fig5`: projected and unconstrained wiping policy on an unseen
//! constraint, ground truth against LWCPL (the paper's Fig. 5): one Table II trial at
//! Nc = 12 and 10% noise; the seven joint velocities along one held-out trajectory.
//! Panels: (a) ground truth `ns_u = N pi`, (b) estimate `N pî`, (c) ground truth `pi`,
//! (d) estimate `pî`.

use anyhow::anyhow;
use plotters::prelude::*;
use serde::Serialize;

use crate::common::{write_atomic, write_json, Options};
use crate::plot::{draw_legend, plot_err, swatch};
use crate::table2::{run_trial, Learner, Protocol, Scores};

#[derive(Debug, Serialize)]
struct Output {
    nc: usize,
    noise: f64,
    /// Samples of the plotted held-out trajectory.
    points: usize,
    /// Errors of LWCPL and LWCCL on all held-out samples of the trial.
    lwcpl: Scores,
    lwccl: Scores,
    /// Per panel, 7 series of joint velocities (rad/s) along the trajectory.
    true_ns_u: Vec<Vec<f64>>,
    learned_ns_u: Vec<Vec<f64>>,
    true_pi: Vec<Vec<f64>>,
    learned_pi: Vec<Vec<f64>>,
}

/// Runs the trial and draws the four panels.
pub fn run(o: &Options) -> anyhow::Result<()> {
    let protocol = if o.quick { Protocol::quick() } else { Protocol::paper() };
    let nc = 12;
    let noise = 0.1;
    let out =
        run_trial(nc, noise, protocol, Learner::default(), crate::common::derive_seed(o.seed, 5))?;
    let test = &out.test;
    let q = test.action_dim();
    let points = protocol.points.min(test.len());
    let pi = test.pi.as_ref().ok_or_else(|| anyhow!("test data without pi"))?;
    let ns_u = test.ns_u.as_ref().ok_or_else(|| anyhow!("test data without ns_u"))?;
    let series = |f: &dyn Fn(usize, usize) -> f64| -> Vec<Vec<f64>> {
        (0..q).map(|j| (0..points).map(|i| f(i, j)).collect()).collect()
    };
    let projected = nullspace_eval::project(out.true_n.view(), out.cpl_pred.as_ref())?;
    let learned_ns = |i: usize, j: usize| -> f64 { projected[(i, j)] };
    let data = Output {
        nc,
        noise,
        points,
        lwcpl: out.trial.cpl,
        lwccl: out.trial.ccl,
        true_ns_u: series(&|i, j| ns_u.row(i)[j]),
        learned_ns_u: series(&learned_ns),
        true_pi: series(&|i, j| pi.row(i)[j]),
        learned_pi: series(&|i, j| out.cpl_pred[(i, j)]),
    };
    let name = if o.quick { "fig5_quick" } else { "fig5" };
    write_json(&o.out, name, &data)?;
    let mut svg = String::new();
    plot(&mut svg, &data)?;
    let path = o.out.join(format!("{name}.svg"));
    write_atomic(&path, svg.as_bytes())?;
    println!(
        "Fig. 5 (unseen orientation, Nc = {nc}, noise {:.0}%): LWCPL nUPE {:.1}e-3, nCPE {:.1}e-3 on the held-out data; wrote {}",
        100.0 * noise,
        1e3 * data.lwcpl.nupe,
        1e3 * data.lwcpl.ncpe,
        path.display()
    );
    Ok(())
}

fn plot(svg: &mut String, d: &Output) -> anyhow::Result<()> {
    let root = SVGBackend::with_string(svg, (1100, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let panels: [(&str, &Vec<Vec<f64>>); 4] = [
        ("(a) ground truth ns_u = N(x) pi(x)", &d.true_ns_u),
        ("(b) estimated N(x) pi_hat(x)", &d.learned_ns_u),
        ("(c) ground truth pi(x)", &d.true_pi),
        ("(d) estimated pi_hat(x)", &d.learned_pi),
    ];
    // One y range per row so truth and estimate are comparable.
    let range = |a: &Vec<Vec<f64>>, b: &Vec<Vec<f64>>| {
        let m = a.iter().chain(b).flatten().fold(1e-6f64, |m, v| m.max(v.abs()));
        1.1 * m
    };
    let r_ns = range(&d.true_ns_u, &d.learned_ns_u);
    let r_pi = range(&d.true_pi, &d.learned_pi);
    let colours = [RED, BLUE, GREEN, MAGENTA, CYAN, BLACK, RGBColor(255, 140, 0)];
    for (k, (area, (title, s))) in root.split_evenly((2, 2)).iter().zip(panels).enumerate() {
        let lim = if k < 2 { r_ns } else { r_pi };
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0f64..d.points as f64, -lim..lim)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .light_line_style(TRANSPARENT)
            .x_desc("sample along the held-out trajectory")
            .y_desc("joint velocity (rad/s)")
            .draw()
            .map_err(plot_err)?;
        for (j, col) in s.iter().enumerate() {
            let c = colours[j % colours.len()];
            chart
                .draw_series(LineSeries::new(
                    col.iter().enumerate().map(|(i, v)| (i as f64, *v)),
                    c.stroke_width(2),
                ))
                .map_err(plot_err)?
                .label(format!("q{}", j + 1))
                .legend(swatch(c.stroke_width(2), 14));
        }
        if k == 0 {
            draw_legend(&mut chart)?;
        }
    }
    root.present().map_err(plot_err)?;
    Ok(())
}
