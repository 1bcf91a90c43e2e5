//! Data files and data sets: `read`, `write`, `simulate_wiping`, `import_`.

use std::io::BufReader;
use std::path::PathBuf;

use nullspace_data::{Dataset, Matrix, Metadata, Stack};
use nullspace_import::{ImportParams, JointOrder, Recording, Smoothing, VelocitySource};
use nullspace_sim::WipingConfig;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{blocks_out, rows_out, vec_out, Input, OrValueError};
use crate::kinematics::load_robot;

/// The names of the arrays a data file holds (SPEC section 7 and 12).
const NAMES: [&str; 11] =
    ["x", "u", "jacobian", "t", "group", "pi", "ns_u", "lambda", "u_obs", "ts_u", "pi_hat"];

/// A data set as a dict of numpy arrays, one entry per array present.
pub(crate) fn to_dict<'py>(py: Python<'py>, d: &Dataset) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    let matrix = |name: &str, m: &Matrix| -> PyResult<()> {
        out.set_item(name, rows_out(py, m.as_slice().to_vec(), m.rows(), m.cols())?)
    };
    let stack = |name: &str, s: &Stack| -> PyResult<()> {
        out.set_item(name, blocks_out(py, s.as_slice().to_vec(), s.shape())?)
    };
    matrix("x", &d.x)?;
    matrix("u", &d.u)?;
    if let Some(j) = &d.jacobian {
        stack("jacobian", j)?;
    }
    if let Some(t) = &d.t {
        out.set_item("t", vec_out(py, t.clone()))?;
    }
    if let Some(g) = &d.group {
        out.set_item("group", vec_out(py, g.clone()))?;
    }
    for (name, m) in [
        ("pi", &d.pi),
        ("ns_u", &d.ns_u),
        ("u_obs", &d.u_obs),
        ("ts_u", &d.ts_u),
        ("pi_hat", &d.pi_hat),
    ] {
        if let Some(m) = m {
            matrix(name, m)?;
        }
    }
    if let Some(l) = &d.lambda {
        stack("lambda", l)?;
    }
    Ok(out)
}

fn matrix_of(obj: &Bound<'_, PyAny>, name: &'static str) -> PyResult<Matrix> {
    let input = Input::new(obj, name, 2)?;
    let r = input.rows()?;
    Matrix::new(r.rows, r.cols, r.values.into_owned()).or_value_error(&format!("`{name}`"))
}

fn stack_of(obj: &Bound<'_, PyAny>, name: &'static str) -> PyResult<Stack> {
    let input = Input::new(obj, name, 3)?;
    let b = input.blocks()?;
    Stack::new(b.len, b.rows, b.cols, b.values.into_owned()).or_value_error(&format!("`{name}`"))
}

/// A data set from a dict of arrays (`x` and `u` required), checked as a file is.
pub(crate) fn from_dict(arrays: &Bound<'_, PyDict>) -> PyResult<Dataset> {
    for key in arrays.keys() {
        let key: String = key.extract()?;
        if !NAMES.contains(&key.as_str()) {
            return Err(PyValueError::new_err(format!(
                "unknown array {key:?}: a data file holds {}",
                NAMES.join(", ")
            )));
        }
    }
    let get = |name: &str| arrays.get_item(name);
    let required = |name: &'static str| -> PyResult<Matrix> {
        let obj = get(name)?.ok_or_else(|| {
            PyValueError::new_err(format!("missing array `{name}`: a data set needs x and u"))
        })?;
        matrix_of(&obj, name)
    };
    let mut d = Dataset::from_states(required("x")?, required("u")?).or_value_error("")?;
    let opt_matrix = |name: &'static str| -> PyResult<Option<Matrix>> {
        get(name)?.filter(|o| !o.is_none()).map(|o| matrix_of(&o, name)).transpose()
    };
    let opt_stack = |name: &'static str| -> PyResult<Option<Stack>> {
        get(name)?.filter(|o| !o.is_none()).map(|o| stack_of(&o, name)).transpose()
    };
    d.jacobian = opt_stack("jacobian")?;
    d.lambda = opt_stack("lambda")?;
    d.pi = opt_matrix("pi")?;
    d.ns_u = opt_matrix("ns_u")?;
    d.u_obs = opt_matrix("u_obs")?;
    d.ts_u = opt_matrix("ts_u")?;
    d.pi_hat = opt_matrix("pi_hat")?;
    d.t = match get("t")?.filter(|o| !o.is_none()) {
        Some(o) => Some(Input::new(&o, "t", 1)?.values()?.into_owned()),
        None => None,
    };
    d.group = crate::convert::groups(get("group")?.as_ref())?;
    d.meta = Metadata::new(concat!("nullspace-python ", env!("CARGO_PKG_VERSION")));
    d.validate().or_value_error("")?;
    Ok(d)
}

/// Reads a data file (`.npz` or `.bin`) into a dict of numpy arrays (SPEC section 7
/// names: `x`, `u`, `jacobian`, `group`, `pi`, `ns_u`, `lambda`, ...).
#[pyfunction]
pub(crate) fn read<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let d = py
        .detach(|| nullspace_data::read(&path))
        .or_value_error(&format!("reading {}", path.display()))?;
    to_dict(py, &d)
}

/// Writes a dict of arrays (`x` and `u` required) as a data file; the extension (`.npz`
/// or `.bin`) picks the format. The arrays are checked as `read` checks a file.
#[pyfunction]
pub(crate) fn write(py: Python<'_>, path: PathBuf, arrays: &Bound<'_, PyDict>) -> PyResult<()> {
    let d = from_dict(arrays)?;
    py.detach(|| nullspace_data::write(&path, &d))
        .or_value_error(&format!("writing {}", path.display()))
}

/// The wiping task of the paper (Section V-A): a KUKA iiwa 7 circling on `constraints`
/// tilted surfaces from `configs` start configurations each, `points` samples an episode,
/// Gaussian noise of std `noise |pi_i|` on the policy. Returns the arrays of
/// `nullspace simulate wiping` (x, u = N pi, jacobian, group, pi, ns_u, lambda, ...),
/// equal to its file for the same arguments and seed.
#[pyfunction]
#[pyo3(signature = (configs=25, constraints=8, points=150, noise=0.0, seed=1, robot="iiwa7"))]
pub(crate) fn simulate_wiping<'py>(
    py: Python<'py>,
    configs: usize,
    constraints: usize,
    points: usize,
    noise: f64,
    seed: u64,
    robot: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let config = WipingConfig { points, noise, ..WipingConfig::default() };
    config.check().or_value_error("points/noise")?;
    let chain = load_robot(robot, None, None)?;
    let normals =
        nullspace_sim::surface_normals(&config, constraints, seed).or_value_error("constraints")?;
    py.check_signals()?;
    let sim = py
        .detach(|| nullspace_sim::generate_with(&config, &chain, &normals, configs, seed, &|| {}))
        .or_value_error("simulating")?;
    to_dict(py, &sim.dataset)
}

/// Reads joint recordings into the arrays of `nullspace import`: `t`, `x` (joint
/// positions), `u` (joint velocities) and, for several recordings, `group` (one each, in
/// the order given). `paths` is one path or a list; `.mcap` files are ROS 2 bags of
/// `sensor_msgs/msg/JointState` on `topic`, `.csv` files `t,q1,...,qn` under a header.
/// The joint order is the movable joints of `robot` or the names in `joints` (a bag
/// needs one of them). `velocity` is `"auto"`, `"recorded"` or `"differentiate"`;
/// `smooth=K` differentiates with a local quadratic over +-K samples.
#[pyfunction]
#[pyo3(signature = (paths, robot=None, joints=None, topic="/joint_states", velocity="auto", smooth=None, allow_gaps=false))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn import_<'py>(
    py: Python<'py>,
    paths: &Bound<'py, PyAny>,
    robot: Option<&str>,
    joints: Option<Vec<String>>,
    topic: &str,
    velocity: &str,
    smooth: Option<usize>,
    allow_gaps: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let paths: Vec<PathBuf> =
        if paths.is_instance_of::<PyList>() { paths.extract()? } else { vec![paths.extract()?] };
    if paths.is_empty() {
        return Err(PyValueError::new_err("give at least one recording (.mcap or .csv)"));
    }
    if robot.is_some() && joints.is_some() {
        return Err(PyValueError::new_err("give robot= or joints=, not both"));
    }
    let joints = match (robot, joints) {
        (Some(robot), _) => JointOrder::Names(
            load_robot(robot, None, None)?.joints().iter().map(|j| j.name.clone()).collect(),
        ),
        (None, Some(names)) => JointOrder::Names(names),
        (None, None) => JointOrder::AsRecorded,
    };
    let velocity = match velocity {
        "auto" => VelocitySource::Auto,
        "recorded" => VelocitySource::Recorded,
        "differentiate" => VelocitySource::Differentiate,
        other => {
            return Err(PyValueError::new_err(format!(
                "velocity={other:?}: expected \"auto\", \"recorded\" or \"differentiate\""
            )))
        }
    };
    let params = ImportParams {
        topic: topic.to_string(),
        joints,
        velocity,
        smoothing: smooth
            .map_or(Smoothing::None, |half_width| Smoothing::LocalQuadratic { half_width }),
        allow_gaps,
        ..ImportParams::default()
    };
    params.check().or_value_error("topic/joints/smooth")?;
    let mut recordings: Vec<Recording> = Vec::with_capacity(paths.len());
    for path in &paths {
        py.check_signals()?;
        let rec = py.detach(|| read_recording(path, &params))?;
        if let Some(first) = recordings.first() {
            if first.joint_names != rec.joint_names {
                return Err(PyValueError::new_err(format!(
                    "{} has joints {:?}, {} has {:?}: one data set needs one joint order",
                    path.display(),
                    rec.joint_names,
                    paths[0].display(),
                    first.joint_names
                )));
            }
        }
        recordings.push(rec);
    }
    let out = PyDict::new(py);
    let n: usize = recordings.iter().map(Recording::len).sum();
    let dof = recordings.first().map_or(0, Recording::dof);
    let concat = |f: fn(&Recording) -> &[f64]| -> Vec<f64> {
        recordings.iter().flat_map(|r| f(r).iter().copied()).collect()
    };
    out.set_item("t", vec_out(py, concat(|r| &r.t)))?;
    out.set_item("x", rows_out(py, concat(|r| &r.positions), n, dof)?)?;
    out.set_item("u", rows_out(py, concat(|r| &r.velocities), n, dof)?)?;
    if recordings.len() > 1 {
        let group: Vec<i64> = recordings
            .iter()
            .zip(0i64..)
            .flat_map(|(r, g)| std::iter::repeat_n(g, r.len()))
            .collect();
        out.set_item("group", vec_out(py, group))?;
    }
    Ok(out)
}

fn read_recording(path: &std::path::Path, params: &ImportParams) -> PyResult<Recording> {
    let context = format!("reading {}", path.display());
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let mcap = match ext.as_deref() {
        Some("mcap") => true,
        Some("csv") => false,
        _ => {
            return Err(PyValueError::new_err(format!(
                "{}: a recording is a .mcap (ROS 2 bag) or a .csv file",
                path.display()
            )))
        }
    };
    let file = std::fs::File::open(path).or_value_error(&context)?;
    // Large buffers: the MCAP reader asks for whole chunks.
    let input = BufReader::with_capacity(1 << 16, file);
    if mcap {
        nullspace_import::read_mcap(input, params).or_value_error(&context)
    } else {
        nullspace_import::read_csv(input, params).or_value_error(&context)
    }
}
