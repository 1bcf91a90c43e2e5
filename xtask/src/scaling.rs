//! `cargo xtask reproduce-scaling [--quick]`: how run time and peak memory grow with the
//! number of samples and of local models (issue 14).
//!
//! Every point runs in a child process (this binary, hidden subcommand `scaling-point`),
//! so its peak resident memory (`VmHWM` of `/proc/self/status`) is its own:
//! - constraint learning against samples (1e3 to 1e7; `--quick`: to 1e5): iiwa 7 frame
//!   Jacobians at pseudo-random configurations and random actions, written once to two raw
//!   files, then streamed back in blocks of [`STREAM`] samples into
//!   `Problem::extend_row_major` and fitted by the closed form (s = 3). The peak memory is
//!   set beside the size the Jacobians would take if held (`N x 9 x 7 x 8` bytes);
//! - policy learning (LWCPL, default fields) against samples, and against the number of
//!   local models at a fixed number of samples;
//! - prediction per sample against the number of local models.
//!
//! Writes `DIR/scaling{,_quick}.{json,md,svg}`; the measured exponent of each curve is the
//! least-squares slope of `log time` against `log size`.

use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use faer::Mat;
use nullspace_constraints::{ConstraintMethod, ConstraintParams, Problem};
use nullspace_kinematics::{Chain, JacobianRows};
use nullspace_policy::{FieldParams, PolicyParams, Projection, ReceptiveFields};
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::common::{write_atomic, write_json, write_markdown, Options};
use crate::plot::{draw_legend, plot_err, swatch};

/// Samples per block read from the files (2.1 MB of Jacobians).
const STREAM: usize = 4096;
/// Task and action dimensions of the constraint data (iiwa 7 frame Jacobians).
const T: usize = 9;
const Q: usize = 7;
/// State and action dimension of the policy data.
const DIM: usize = 7;

/// One measured point.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Point {
    /// `constraint`, `policy` or `predict`.
    pub task: String,
    /// What grows: `samples` or `models`.
    pub against: String,
    /// Its value.
    pub size: usize,
    /// Samples of the run (equal to `size` when `against` is `samples`).
    pub samples: usize,
    /// Local models of a policy (0 for constraint learning).
    pub models: usize,
    /// Wall time in seconds (for `predict`: per predicted sample).
    pub seconds: f64,
    /// Peak resident memory of the child process, MB.
    pub peak_mb: f64,
    /// Memory the Jacobians would take if held at once, MB (constraint learning only).
    pub held_mb: f64,
}

/// Arguments of the hidden `scaling-point` subcommand (one point, in a child process).
#[derive(Debug, Clone, clap::Args)]
pub struct PointArgs {
    /// `constraint`, `policy-samples` or `policy-models`.
    pub kind: String,
    /// Samples (or, for `policy-models`, local models).
    pub size: usize,
    /// Folder of the constraint data files.
    pub dir: PathBuf,
    /// Samples of a `policy-models` run.
    #[arg(long, default_value_t = 10_000)]
    pub samples: usize,
    /// Seed of the data.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Least-squares slope of `ln y` against `ln x`.
pub fn exponent(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (lx, ly): (Vec<f64>, Vec<f64>) = points.iter().map(|(x, y)| (x.ln(), y.ln())).unzip();
    let (mx, my) = (lx.iter().sum::<f64>() / n, ly.iter().sum::<f64>() / n);
    let sxy: f64 = lx.iter().zip(&ly).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = lx.iter().map(|x| (x - mx).powi(2)).sum();
    sxy / sxx
}

pub fn run(o: &Options) -> anyhow::Result<()> {
    let (constraint, policy, models, fixed): (&[usize], &[usize], &[usize], usize) = if o.quick {
        (&[1_000, 10_000, 100_000], &[1_000, 3_000, 10_000], &[5, 10, 20], 3_000)
    } else {
        (
            &[1_000, 10_000, 100_000, 1_000_000, 10_000_000],
            &[1_000, 3_000, 10_000, 30_000, 100_000],
            &[5, 10, 20, 40, 80, 160],
            10_000,
        )
    };
    let dir = std::env::temp_dir().join(format!("nullspace-scaling-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let largest = constraint.iter().copied().max().unwrap_or(0);
    let result = (|| {
        write_constraint_data(&dir, largest, o.seed)?;
        let mut points = Vec::new();
        for &n in constraint {
            points.extend(child(&["constraint", &n.to_string()], &dir, o.seed)?);
        }
        for &n in policy {
            points.extend(child(&["policy-samples", &n.to_string()], &dir, o.seed)?);
        }
        for &k in models {
            let args = ["policy-models", &k.to_string(), "--samples", &fixed.to_string()];
            points.extend(child(&args, &dir, o.seed)?);
        }
        Ok::<_, anyhow::Error>(points)
    })();
    let _ = std::fs::remove_dir_all(&dir);
    let points = result?;
    report(o, &points)
}

/// Runs one point in a child process and reads its JSON points from stdout.
fn child(args: &[&str], dir: &Path, seed: u64) -> anyhow::Result<Vec<Point>> {
    let exe = std::env::current_exe().context("locating the xtask binary")?;
    let out = std::process::Command::new(exe)
        .arg("scaling-point")
        .args(args)
        .arg(dir)
        .args(["--seed", &seed.to_string()])
        .output()
        .context("running a scaling point")?;
    anyhow::ensure!(
        out.status.success(),
        "scaling point {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let points: Vec<Point> =
        serde_json::from_slice(&out.stdout).context("reading a scaling point's output")?;
    for p in &points {
        eprintln!(
            "{} vs {} = {}: {:.4e} s, peak {:.1} MB",
            p.task, p.against, p.size, p.seconds, p.peak_mb
        );
    }
    Ok(points)
}

/// The raw files of the constraint points: `jacobians.f64` (`N x 9 x 7`) and `u.f64`
/// (`N x 7`), little-endian, written block by block.
fn write_constraint_data(dir: &Path, n: usize, seed: u64) -> anyhow::Result<()> {
    let chain = Chain::iiwa7();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let open = |name: &str| -> anyhow::Result<BufWriter<std::fs::File>> {
        let path = dir.join(name);
        Ok(BufWriter::new(
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        ))
    };
    let (mut jf, mut uf) = (open("jacobians.f64")?, open("u.f64")?);
    let mut jac = vec![0.0; STREAM * T * Q];
    let mut bytes = Vec::with_capacity(STREAM * T * Q * 8);
    let mut done = 0;
    while done < n {
        let k = STREAM.min(n - done);
        let q: Vec<f64> = (0..k * Q).map(|_| rng.random_range(-2.5..2.5)).collect();
        let u: Vec<f64> = (0..k * Q).map(|_| rng.random_range(-1.0..1.0)).collect();
        chain.jacobians_batch(&q, JacobianRows::Frame, &mut jac[..k * T * Q])?;
        for (file, values) in [(&mut jf, &jac[..k * T * Q]), (&mut uf, &u[..])] {
            bytes.clear();
            bytes.extend(values.iter().flat_map(|x| x.to_le_bytes()));
            file.write_all(&bytes).context("writing the scaling data")?;
        }
        done += k;
    }
    jf.flush().context("writing the scaling data")?;
    uf.flush().context("writing the scaling data")?;
    Ok(())
}

/// Peak resident memory of this process so far, MB (`VmHWM`).
fn peak_mb() -> anyhow::Result<f64> {
    let status =
        std::fs::read_to_string("/proc/self/status").context("reading /proc/self/status")?;
    let kb = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .context("no VmHWM in /proc/self/status")?;
    Ok(kb / 1024.0)
}

/// The hidden `scaling-point` subcommand: measures one point, prints its JSON.
pub fn point(a: &PointArgs) -> anyhow::Result<()> {
    let points = match a.kind.as_str() {
        "constraint" => vec![constraint_point(&a.dir, a.size)?],
        "policy-samples" => policy_point(a.size, None, a.seed)?,
        "policy-models" => policy_point(a.samples, Some(a.size), a.seed)?,
        other => anyhow::bail!("unknown scaling point {other}"),
    };
    println!("{}", serde_json::to_string(&points)?);
    Ok(())
}

/// Streams the first `n` samples of the data files into a problem and fits it.
fn constraint_point(dir: &Path, n: usize) -> anyhow::Result<Point> {
    let start = Instant::now();
    let open = |name: &str| -> anyhow::Result<BufReader<std::fs::File>> {
        let path = dir.join(name);
        Ok(BufReader::new(
            std::fs::File::open(&path).with_context(|| format!("opening {}", path.display()))?,
        ))
    };
    let (mut jf, mut uf) = (open("jacobians.f64")?, open("u.f64")?);
    let mut problem = Problem::new(T)?;
    let (mut jac, mut u) = (vec![0.0; STREAM * T * Q], vec![0.0; STREAM * Q]);
    let mut bytes = vec![0u8; STREAM * T * Q * 8];
    let mut done = 0;
    while done < n {
        let k = STREAM.min(n - done);
        for (file, values) in [(&mut jf, &mut jac[..k * T * Q]), (&mut uf, &mut u[..k * Q])] {
            let raw = &mut bytes[..values.len() * 8];
            file.read_exact(raw).context("reading the scaling data")?;
            for (v, b) in values.iter_mut().zip(raw.chunks_exact(8)) {
                let mut le = [0u8; 8];
                le.copy_from_slice(b);
                *v = f64::from_le_bytes(le);
            }
        }
        problem.extend_row_major(Q, &jac[..k * T * Q], &u[..k * Q])?;
        done += k;
    }
    let params =
        ConstraintParams { method: ConstraintMethod::Eigen, rows: Some(3), ..Default::default() };
    params.fit(&problem)?;
    Ok(Point {
        task: "constraint".into(),
        against: "samples".into(),
        size: n,
        samples: n,
        models: 0,
        seconds: start.elapsed().as_secs_f64(),
        peak_mb: peak_mb()?,
        held_mb: (n * T * Q * 8) as f64 / 1e6,
    })
}

/// LWCPL on `n` samples (states on a 2-D sheet in 7-D) of a smooth policy seen through
/// random rank-4 projectors, with
/// the default fields (`models: None`, the coverage rule) or `models` k-means centres;
/// with `models`, also the prediction time per sample on 10 000 new states.
fn policy_point(n: usize, models: Option<usize>, seed: u64) -> anyhow::Result<Vec<Point>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // States on a smooth 2-D sheet in 7-D, as demonstrations are (a few task variables
    // drive all joints): uniform 7-D states would need one local model per sample to
    // meet the coverage rule.
    let sheet = |a: f64, b: f64| -> [f64; DIM] {
        std::array::from_fn(|i| {
            let k = i as f64;
            0.8 * ((0.5 + 0.2 * k) * a + (1.1 - 0.15 * k) * b + 0.4 * k).sin()
        })
    };
    let mut states = |count: usize| -> Vec<f64> {
        (0..count)
            .flat_map(|_| sheet(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5)))
            .collect()
    };
    let flat = states(n);
    let tests = if models.is_some() { states(10_000) } else { Vec::new() };
    let x = Mat::from_fn(n, DIM, |i, j| flat[i * DIM + j]);
    let pi = |x: &[f64]| -> [f64; DIM] {
        std::array::from_fn(|i| (2.0 * x[i]).sin() + 0.5 * x[(i + 1) % DIM])
    };
    let mut projectors = Vec::with_capacity(n * DIM * DIM);
    let mut ns_u = Mat::zeros(n, DIM);
    for s in 0..n {
        // N = I - sum_r a_r a_r^T for three orthonormal random rows
        let mut rows: Vec<[f64; DIM]> = Vec::new();
        for _ in 0..3 {
            let mut a: [f64; DIM] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            for b in &rows {
                let d: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
                a.iter_mut().zip(b).for_each(|(x, y)| *x -= d * y);
            }
            let norm = a.iter().map(|v| v * v).sum::<f64>().sqrt();
            a.iter_mut().for_each(|v| *v /= norm);
            rows.push(a);
        }
        let xs: Vec<f64> = (0..DIM).map(|j| x[(s, j)]).collect();
        let p = pi(&xs);
        for i in 0..DIM {
            let mut acc = 0.0;
            for j in 0..DIM {
                let proj: f64 = rows.iter().map(|a| a[i] * a[j]).sum();
                let e = if i == j { 1.0 - proj } else { -proj };
                projectors.push(e);
                acc += e * p[j];
            }
            ns_u[(s, i)] = acc;
        }
    }
    let start = Instant::now();
    let fields =
        ReceptiveFields::allocate(x.as_ref(), &FieldParams::with_models(models, 100.0, seed))?;
    let stack = nullspace_data::StackRef::new(&projectors, n, DIM, DIM)?;
    let fit =
        PolicyParams::default().fit(x.as_ref(), ns_u.as_ref(), Projection::Cpl(stack), &fields)?;
    let seconds = start.elapsed().as_secs_f64();
    let peak = peak_mb()?;
    let k = fit.policy.models();
    let against = if models.is_some() { "models" } else { "samples" };
    let size = models.unwrap_or(n);
    let mut points = vec![Point {
        task: "policy".into(),
        against: against.into(),
        size,
        samples: n,
        models: k,
        seconds,
        peak_mb: peak,
        held_mb: 0.0,
    }];
    if models.is_some() {
        let mut out = [0.0; DIM];
        let mut check = 0.0;
        let start = Instant::now();
        for s in tests.chunks_exact(DIM) {
            fit.policy.predict_into(s, &mut out)?;
            check += out[0];
        }
        let per = start.elapsed().as_secs_f64() / (tests.len() / DIM) as f64;
        anyhow::ensure!(check.is_finite(), "non-finite prediction");
        points.push(Point {
            task: "predict".into(),
            against: "models".into(),
            size,
            samples: n,
            models: k,
            seconds: per,
            peak_mb: peak_mb()?,
            held_mb: 0.0,
        });
    }
    Ok(points)
}

/// What the curves show, by mechanism (the numbers are in the tables above).
const NOTES: &str = "
Notes.
- Constraint learning streams: the peak memory stays flat (one block of 4096 samples,
  2 MB, plus the binary) while the Jacobians it reads grow to 5 GB at 1e7 samples. Its time
  is set by reading the files (page cache or disk) and converting the bytes; building M and
  G is about 70 ns of it per sample, and the fit on M does not depend on the number of
  samples. An exponent below 1 comes from the fixed costs of the smaller points.
- Policy learning against samples is worse than linear, in time and in memory, because
  with the default fields both factors of its work grow with N: the coverage rule places
  about N / 100 centres (column models), and the default width is a fixed fraction of the
  data's spread, so each receptive field keeps a fixed fraction of all samples above the
  weight cut-off. The (sample, model) pairs, and with them the weight table and the
  weighted normal equations, grow as N^2. At a fixed number of local models (the curve
  against models) the cost is linear in the models and so linear in N.
- Prediction per sample grows about linearly with the number of local models (the
  exponent over the three largest points in the table).
";

/// The curves: (task, against, label).
const CURVES: [(&str, &str, &str); 4] = [
    ("constraint", "samples", "constraint learning vs samples"),
    ("policy", "samples", "policy learning vs samples"),
    ("policy", "models", "policy learning vs models"),
    ("predict", "models", "prediction per sample vs models"),
];

fn curve<'a>(points: &'a [Point], task: &str, against: &str) -> Vec<&'a Point> {
    points.iter().filter(|p| p.task == task && p.against == against).collect()
}

fn report(o: &Options, points: &[Point]) -> anyhow::Result<()> {
    let name = if o.quick { "scaling_quick" } else { "scaling" };
    let mut md = String::from(
        "## How cost grows (`cargo xtask reproduce-scaling`)\n\nOne child process per point; peak memory is its `VmHWM`. Exponents: least-squares slope of log time (log peak memory) against log size, over all points and over the three largest (fixed costs such as process start dominate the smallest).\n\n| curve | exponent (time) | exponent (time, 3 largest) | exponent (peak memory) | points |\n|---|---|---|---|---|\n",
    );
    for (task, against, label) in CURVES {
        let c = curve(points, task, against);
        if c.len() < 2 {
            continue;
        }
        let time: Vec<(f64, f64)> = c.iter().map(|p| (p.size as f64, p.seconds)).collect();
        let mem: Vec<(f64, f64)> = c.iter().map(|p| (p.size as f64, p.peak_mb)).collect();
        md.push_str(&format!(
            "| {label} | {:.2} | {:.2} | {:.2} | {} |\n",
            exponent(&time),
            exponent(&time[time.len().saturating_sub(3)..]),
            exponent(&mem),
            c.len()
        ));
    }
    md.push_str("\n| task | against | size | samples | models | time | peak memory (MB) | Jacobians if held (MB) |\n|---|---|---|---|---|---|---|---|\n");
    for p in points {
        let time = if p.task == "predict" {
            format!("{:.2} µs / sample", p.seconds * 1e6)
        } else {
            format!("{:.4} s", p.seconds)
        };
        let held = if p.held_mb > 0.0 { format!("{:.1}", p.held_mb) } else { "-".into() };
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {time} | {:.1} | {held} |\n",
            p.task, p.against, p.size, p.samples, p.models, p.peak_mb
        ));
    }
    md.push_str(NOTES);
    write_json(&o.out, name, &points)?;
    let mut svg = String::new();
    plot(&mut svg, points)?;
    write_atomic(&o.out.join(format!("{name}.svg")), svg.as_bytes())?;
    write_markdown(&o.out, name, &md)?;
    Ok(())
}

fn plot(svg: &mut String, points: &[Point]) -> anyhow::Result<()> {
    let root = SVGBackend::with_string(svg, (960, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let (left, right) = root.split_horizontally(480);
    let colours = [RED, BLUE, GREEN, MAGENTA];
    for (area, value, title, desc) in [
        (&left, 0usize, "time against size", "seconds (prediction: per sample)"),
        (&right, 1, "peak memory against size", "peak resident memory (MB)"),
    ] {
        let get = |p: &Point| if value == 0 { p.seconds } else { p.peak_mb };
        let (lo, hi) = points
            .iter()
            .map(get)
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let xmax = points.iter().map(|p| p.size).max().unwrap_or(10) as f64;
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d((2.0f64..2.0 * xmax).log_scale(), (lo / 2.0..hi * 2.0).log_scale())
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("samples, or local models")
            .y_desc(desc)
            .x_label_formatter(&|v| format!("{v:.0e}"))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()
            .map_err(plot_err)?;
        for ((task, against, label), colour) in CURVES.iter().zip(colours) {
            let pts: Vec<(f64, f64)> =
                curve(points, task, against).iter().map(|p| (p.size as f64, get(p))).collect();
            if pts.is_empty() {
                continue;
            }
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(plot_err)?
                .label(*label)
                .legend(swatch(colour.stroke_width(2), 18));
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(plot_err)?;
        }
        draw_legend(&mut chart)?;
    }
    root.present().map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exponent_of_a_power_law() {
        let pts: Vec<(f64, f64)> =
            [1e3, 1e4, 1e5].iter().map(|&x: &f64| (x, 3.0 * x.powf(1.5))).collect();
        assert!((exponent(&pts) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn peak_memory_is_read() {
        let mb = peak_mb().expect("VmHWM");
        assert!(mb > 0.1, "{mb}");
    }
}
