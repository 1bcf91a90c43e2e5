//! The [`Dataset`] type: the arrays of `docs/data.md` and their consistency rules.

use serde::{Deserialize, Serialize};

use crate::array::{Matrix, Stack};
use crate::error::{Error, Shape};

/// Version of the data layout written into [`Metadata::version`] and into the binary header.
/// Version 2 made `jacobian` optional and added `t`.
pub const FORMAT_VERSION: u32 = 2;

/// Provenance of a data set: who made it, from which seed and configuration.
///
/// Stored in `.npz` files as the array `meta`, a `uint8` array holding this struct as UTF-8
/// JSON (decode in numpy with `json.loads(bytes(f["meta"]))`). Unknown JSON keys are ignored
/// and missing keys take their [`Default`] values, so files written by other tools load.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Metadata {
    /// Data layout version ([`FORMAT_VERSION`] for files written by this crate).
    pub version: u32,
    /// Program that produced the data (e.g. `"nullspace-sim 0.1.0"`), empty if unknown.
    pub generator: String,
    /// Master seed of the generator, if any.
    pub seed: Option<u64>,
    /// The generator's configuration, as a JSON document.
    pub config: Option<String>,
}

impl Default for Metadata {
    fn default() -> Self {
        Metadata { version: FORMAT_VERSION, generator: String::new(), seed: None, config: None }
    }
}

impl Metadata {
    /// Metadata naming `generator`, current version, no seed or config.
    pub fn new(generator: impl Into<String>) -> Metadata {
        Metadata { generator: generator.into(), ..Metadata::default() }
    }
}

/// N samples of the model `u(x) = A(x)^+ b(x) + N(x) pi(x)`, `A(x) = Lambda J(x)`
/// (paper eq. 1, 2, 9); the arrays and shapes of `docs/data.md`. Row `n` of every
/// per-sample array belongs to sample `n`.
///
/// Fields are public so data can be built directly; [`Dataset::validate`] checks that
/// they agree (it runs on every [`read`](crate::read) and [`write`](fn@crate::write)).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dataset {
    /// `(N, n)` states `x_n`.
    pub x: Matrix,
    /// `(N, q)` actions used for learning (for constraint learning: the null-space
    /// component `N(x_n) pi(x_n)`, possibly noisy).
    pub u: Matrix,
    /// `(N, t, q)` known `J(x_n)` (eq. 9); absent in a recording before
    /// `nullspace jacobians` adds it. Learners that need it ask [`Dataset::jacobian`].
    pub jacobian: Option<Stack>,
    /// `(N,)` time stamps in seconds (recordings and person-like demonstrations).
    pub t: Option<Vec<f64>>,
    /// `(N,)` constraint set of each sample, 0-based; `None` means one set (group 0).
    pub group: Option<Vec<i64>>,
    /// `(N, q)` ground truth unconstrained policy `pi(x_n)`.
    pub pi: Option<Matrix>,
    /// `(N, q)` ground truth noise-free null-space component `N(x_n) pi(x_n)`.
    pub ns_u: Option<Matrix>,
    /// `(G, s, t)` ground truth `Lambda` of each set, indexed by group id.
    pub lambda: Option<Stack>,
    /// `(N, q)` raw observed action `u = A^+ b + N pi` (eq. 1).
    pub u_obs: Option<Matrix>,
    /// `(N, q)` task part `A^+ b`.
    pub ts_u: Option<Matrix>,
    /// `(N, q)` predicted policy `pi_hat(x_n)` (written by `nullspace predict`).
    pub pi_hat: Option<Matrix>,
    /// Provenance.
    pub meta: Metadata,
}

/// The two parts of [`Dataset::hold_out_groups`].
#[derive(Clone, Debug, PartialEq)]
pub struct Split {
    /// Samples of the training constraint sets.
    pub train: Dataset,
    /// Samples of the held-out constraint sets.
    pub test: Dataset,
}

fn shape_err(array: &str, expected: String, found: &[usize]) -> Error {
    Error::ArrayShape { array: array.to_string(), expected, found: Shape(found.to_vec()) }
}

pub(crate) fn check_finite(array: &str, values: &[f64]) -> Result<(), Error> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => {
            Err(Error::NonFinite { array: array.to_string(), index, value: values[index] })
        }
    }
}

/// The shapes of a data set's arrays, checked against each other by [`Shapes::check`]
/// (the shape rules of [`Dataset::validate`], which a streamed read applies to the
/// headers of a file before reading any values).
#[derive(Clone, Debug)]
pub(crate) struct Shapes {
    pub(crate) x: [usize; 2],
    pub(crate) u: [usize; 2],
    pub(crate) jacobian: Option<[usize; 3]>,
    pub(crate) t: Option<usize>,
    pub(crate) optional: [(&'static str, Option<[usize; 2]>); 5],
    pub(crate) group: Option<usize>,
    pub(crate) lambda: Option<[usize; 3]>,
}

impl Shapes {
    pub(crate) fn check(&self) -> Result<(), Error> {
        let n = self.x[0];
        let q = self.u[1];
        // Zero-width arrays describe no state, action or task at all; refusing them here
        // spares every consumer a division by, or a chunking of, zero.
        if self.x[1] == 0 {
            return Err(shape_err("x", "n >= 1".into(), &self.x));
        }
        if q == 0 {
            return Err(shape_err("u", "q >= 1".into(), &self.u));
        }
        if self.u[0] != n {
            return Err(shape_err("u", format!("(N, q) with N = {n} (rows of `x`)"), &self.u));
        }
        if let Some(jacobian) = &self.jacobian {
            if jacobian[1] == 0 {
                return Err(shape_err("jacobian", "t >= 1".into(), jacobian));
            }
            if jacobian[0] != n || jacobian[2] != q {
                return Err(shape_err(
                    "jacobian",
                    format!("(N, t, q) with N = {n} (rows of `x`), q = {q} (columns of `u`)"),
                    jacobian,
                ));
            }
        }
        if let Some(stamps) = self.t {
            if stamps != n {
                return Err(shape_err("t", format!("(N,) = ({n},)"), &[stamps]));
            }
        }
        for (name, m) in &self.optional {
            if let Some(m) = m {
                if *m != [n, q] {
                    return Err(shape_err(name, format!("(N, q) = ({n}, {q})"), m));
                }
            }
        }
        if let Some(g) = self.group {
            if g != n {
                return Err(shape_err("group", format!("(N,) = ({n},)"), &[g]));
            }
        }
        if let Some(l) = &self.lambda {
            let t = self.jacobian.map_or(l[2], |j| j[1]);
            if l[2] != t {
                return Err(shape_err(
                    "lambda",
                    format!("(G, s, t) with t = {t} (rows of `jacobian`)"),
                    l,
                ));
            }
        }
        Ok(())
    }
}

/// Refuses negative group ids (`offset`: the sample of `g[0]`); returns the largest id
/// and the sample where it first occurs (`None` for no ids).
pub(crate) fn check_group_ids(g: &[i64], offset: usize) -> Result<Option<(i64, usize)>, Error> {
    let mut max: Option<(i64, usize)> = None;
    for (index, &v) in g.iter().enumerate() {
        if v < 0 {
            return Err(Error::InvalidGroup {
                index: index + offset,
                value: v as f64,
                reason: "group ids are 0-based and must not be negative",
            });
        }
        if max.is_none_or(|(m, _)| v > m) {
            max = Some((v, index + offset));
        }
    }
    Ok(max)
}

/// The error of a group id `value` (first at sample `index`) beyond the matrices of `lambda`.
pub(crate) fn no_lambda_entry(index: usize, value: i64) -> Error {
    Error::InvalidGroup {
        index,
        value: value as f64,
        reason: "no `lambda` entry for this group (lambda has too few matrices)",
    }
}

impl Dataset {
    /// A data set of the required arrays only, with default metadata.
    ///
    /// # Errors
    /// As [`Dataset::validate`].
    pub fn new(x: Matrix, u: Matrix, jacobian: Stack) -> Result<Dataset, Error> {
        let mut d = Dataset::from_states(x, u)?;
        d.jacobian = Some(jacobian);
        d.validate()?;
        Ok(d)
    }

    /// A data set of states and actions only (a recording before its Jacobians are
    /// computed), with default metadata.
    ///
    /// # Errors
    /// As [`Dataset::validate`].
    pub fn from_states(x: Matrix, u: Matrix) -> Result<Dataset, Error> {
        let d = Dataset {
            x,
            u,
            jacobian: None,
            t: None,
            group: None,
            pi: None,
            ns_u: None,
            lambda: None,
            u_obs: None,
            ts_u: None,
            pi_hat: None,
            meta: Metadata::default(),
        };
        d.validate()?;
        Ok(d)
    }

    /// Number of samples N (rows of `x`).
    pub fn len(&self) -> usize {
        self.x.rows()
    }

    /// `true` if there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Dimension `n` of the state.
    pub fn state_dim(&self) -> usize {
        self.x.cols()
    }

    /// Dimension `q` of the action.
    pub fn action_dim(&self) -> usize {
        self.u.cols()
    }

    /// The known Jacobians `J(x_n)`, `(N, t, q)`.
    ///
    /// # Errors
    /// [`Error::MissingArray`] naming `jacobian` when the data set has none.
    pub fn jacobian(&self) -> Result<&Stack, Error> {
        self.jacobian.as_ref().ok_or_else(|| Error::MissingArray { array: "jacobian".into() })
    }

    /// Rows `t` of the known Jacobian `J(x)`, 0 when the data set has no `jacobian`.
    pub fn jacobian_rows(&self) -> usize {
        self.jacobian.as_ref().map_or(0, Stack::rows)
    }

    /// Group (constraint set) of sample `i`: `group[i]`, or 0 when `group` is `None`.
    ///
    /// # Panics
    /// If `group` is present and `i` is out of range.
    pub fn group_of(&self, i: usize) -> i64 {
        self.group.as_ref().map_or(0, |g| g[i])
    }

    /// Distinct group ids present in the samples, sorted ascending (`[0]` when `group` is
    /// `None`, empty for an empty data set).
    pub fn groups(&self) -> Vec<i64> {
        match &self.group {
            None if self.is_empty() => Vec::new(),
            None => vec![0],
            Some(g) => {
                let mut v = g.clone();
                v.sort_unstable();
                v.dedup();
                v
            }
        }
    }

    /// Indices of the samples in group `g`, ascending.
    pub fn indices_of_group(&self, g: i64) -> Vec<usize> {
        match &self.group {
            None if g == 0 => (0..self.len()).collect(),
            None => Vec::new(),
            Some(groups) => {
                groups.iter().enumerate().filter(|&(_, &v)| v == g).map(|(i, _)| i).collect()
            }
        }
    }

    /// The data set of samples `idx` (in that order; repeats allowed). `lambda` and `meta`
    /// are kept whole, so group ids keep their meaning.
    ///
    /// # Panics
    /// If an index is `>= len()`; see [`Dataset::try_subset`] for a checked form.
    pub fn subset(&self, idx: &[usize]) -> Dataset {
        let opt = |m: &Option<Matrix>| m.as_ref().map(|m| m.select_rows(idx));
        Dataset {
            x: self.x.select_rows(idx),
            u: self.u.select_rows(idx),
            jacobian: self.jacobian.as_ref().map(|j| j.select(idx)),
            t: self.t.as_ref().map(|t| idx.iter().map(|&i| t[i]).collect()),
            group: self.group.as_ref().map(|g| idx.iter().map(|&i| g[i]).collect()),
            pi: opt(&self.pi),
            ns_u: opt(&self.ns_u),
            lambda: self.lambda.clone(),
            u_obs: opt(&self.u_obs),
            ts_u: opt(&self.ts_u),
            pi_hat: opt(&self.pi_hat),
            meta: self.meta.clone(),
        }
    }

    /// The samples of the groups `groups` (in sample order), e.g. the training
    /// orientations of a split by constraint set. `lambda` and `meta` are kept whole.
    pub fn subset_groups(&self, groups: &[i64]) -> Dataset {
        let idx: Vec<usize> =
            (0..self.len()).filter(|&i| groups.contains(&self.group_of(i))).collect();
        self.subset(&idx)
    }

    /// Splits by constraint set: the `held_out` groups with the highest ids are the test
    /// part, the others the training part, each in sample order (the paper's protocol of
    /// Section V-B, where whole surface orientations are unseen in training).
    ///
    /// # Errors
    /// [`Error::InvalidSplit`] unless `1 <= held_out < ` the number of groups.
    pub fn hold_out_groups(&self, held_out: usize) -> Result<Split, Error> {
        let groups = self.groups();
        if held_out == 0 || held_out >= groups.len() {
            return Err(Error::InvalidSplit { groups: groups.len(), held_out });
        }
        let first_test = groups[groups.len() - held_out];
        let (test, train): (Vec<usize>, Vec<usize>) =
            (0..self.len()).partition(|&i| self.group_of(i) >= first_test);
        Ok(Split { train: self.subset(&train), test: self.subset(&test) })
    }

    /// Ground truth `Lambda` of group `g` (`s x t`, row-major), if `lambda` is present and
    /// has an entry for `g`.
    pub fn lambda_of(&self, g: i64) -> Option<&[f64]> {
        let l = self.lambda.as_ref()?;
        let k = usize::try_from(g).ok().filter(|&k| k < l.len())?;
        Some(l.matrix(k))
    }

    /// [`Dataset::subset`] that reports an out-of-range index instead of panicking.
    ///
    /// # Errors
    /// [`Error::IndexOutOfRange`] naming the first bad index.
    pub fn try_subset(&self, idx: &[usize]) -> Result<Dataset, Error> {
        let len = self.len();
        if let Some(&index) = idx.iter().find(|&&i| i >= len) {
            return Err(Error::IndexOutOfRange { index, len });
        }
        Ok(self.subset(idx))
    }

    /// Check that the arrays agree with each other and hold only finite values.
    ///
    /// With `N = x.rows()`, `q = u.cols()`, `t = jacobian.rows()`: `u` is `(N, q)`,
    /// `jacobian` `(N, t, q)`, `t` and `group` `(N,)` with group values `>= 0`; `pi`,
    /// `ns_u`, `u_obs`, `ts_u`, `pi_hat` are `(N, q)`; `lambda` is `(G, s, t)` with
    /// `G > max(group)` (and `t` the rows of `jacobian` when both are present).
    ///
    /// # Errors
    /// [`Error::ArrayShape`], [`Error::InvalidGroup`] or [`Error::NonFinite`], naming the array.
    pub fn validate(&self) -> Result<(), Error> {
        let optional = self.optional_matrices().map(|(name, m)| (name, m.map(Matrix::shape)));
        Shapes {
            x: self.x.shape(),
            u: self.u.shape(),
            jacobian: self.jacobian.as_ref().map(Stack::shape),
            t: self.t.as_ref().map(Vec::len),
            optional,
            group: self.group.as_ref().map(Vec::len),
            lambda: self.lambda.as_ref().map(Stack::shape),
        }
        .check()?;
        let n = self.len();
        let max_group = match &self.group {
            Some(g) => check_group_ids(g, 0)?.map_or(0, |(max, _)| max),
            None => 0,
        };
        if let Some(l) = &self.lambda {
            if n > 0 && (l.len() as u64) <= max_group as u64 {
                let index =
                    self.group.as_ref().and_then(|g| g.iter().position(|&v| v == max_group));
                return Err(no_lambda_entry(index.unwrap_or(0), max_group));
            }
            check_finite("lambda", l.as_slice())?;
        }
        check_finite("x", self.x.as_slice())?;
        check_finite("u", self.u.as_slice())?;
        if let Some(jacobian) = &self.jacobian {
            check_finite("jacobian", jacobian.as_slice())?;
        }
        if let Some(stamps) = &self.t {
            check_finite("t", stamps)?;
        }
        for (name, m) in self.optional_matrices() {
            if let Some(m) = m {
                check_finite(name, m.as_slice())?;
            }
        }
        Ok(())
    }

    /// The optional `(N, q)` arrays with their file names.
    pub(crate) fn optional_matrices(&self) -> [(&'static str, Option<&Matrix>); 5] {
        [
            ("pi", self.pi.as_ref()),
            ("ns_u", self.ns_u.as_ref()),
            ("u_obs", self.u_obs.as_ref()),
            ("ts_u", self.ts_u.as_ref()),
            ("pi_hat", self.pi_hat.as_ref()),
        ]
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn small() -> Dataset {
        let mut d = Dataset::new(
            Matrix::new(3, 2, vec![0., 1., 2., 3., 4., 5.]).unwrap(),
            Matrix::new(3, 1, vec![1., 2., 3.]).unwrap(),
            Stack::new(3, 2, 1, vec![1., 0., 0., 1., 1., 1.]).unwrap(),
        )
        .unwrap();
        d.group = Some(vec![1, 0, 1]);
        d
    }

    #[test]
    fn groups_are_distinct_and_sorted() {
        let d = small();
        assert_eq!(d.groups(), vec![0, 1]);
        assert_eq!(d.indices_of_group(1), vec![0, 2]);
        assert_eq!(d.indices_of_group(7), Vec::<usize>::new());
        let mut one = d.clone();
        one.group = None;
        assert_eq!(one.groups(), vec![0]);
        assert_eq!(one.indices_of_group(0), vec![0, 1, 2]);
        assert_eq!(one.group_of(2), 0);
        assert_eq!(d.group_of(2), 1);
    }

    #[test]
    fn subset_takes_rows_in_order() {
        let d = small();
        let s = d.subset(&[2, 0]);
        assert_eq!(s.len(), 2);
        assert_eq!(s.x.row(0), &[4., 5.]);
        assert_eq!(s.jacobian.as_ref().unwrap().matrix(1), &[1., 0.]);
        assert_eq!(s.group, Some(vec![1, 1]));
        s.validate().unwrap();
        assert!(matches!(d.try_subset(&[0, 3]), Err(Error::IndexOutOfRange { index: 3, len: 3 })));
    }

    #[test]
    fn group_helpers_select_samples_and_lambda() {
        let mut d = small();
        d.lambda = Some(Stack::new(2, 1, 2, vec![1., 0., 0., 1.]).unwrap());
        let s = d.subset_groups(&[1]);
        assert_eq!(s.group, Some(vec![1, 1]));
        assert_eq!(s.x.as_slice(), &[0., 1., 4., 5.]);
        assert_eq!(d.subset_groups(&[0, 1]), d);
        assert_eq!(d.lambda_of(1), Some(&[0., 1.][..]));
        assert_eq!(d.lambda_of(2), None);
        assert_eq!(d.lambda_of(-1), None);
    }

    #[test]
    fn types_can_cross_threads() {
        fn check<T: Send + Sync + 'static>() {}
        check::<Dataset>();
        check::<Error>();
    }

    #[test]
    fn zero_width_arrays_are_refused() {
        let mut d = small();
        let n = d.len();
        d.u = Matrix::zeros(n, 0);
        d.jacobian = Some(Stack::zeros(n, d.jacobian_rows(), 0));
        d.pi = None;
        d.ns_u = None;
        d.u_obs = None;
        d.ts_u = None;
        d.pi_hat = None;
        assert!(matches!(d.validate(), Err(Error::ArrayShape { array, .. }) if array == "u"));
        let mut d = small();
        d.x = Matrix::zeros(n, 0);
        assert!(matches!(d.validate(), Err(Error::ArrayShape { array, .. }) if array == "x"));
    }

    #[test]
    fn validate_names_the_bad_array() {
        let mut d = small();
        d.pi = Some(Matrix::zeros(3, 2));
        assert!(matches!(d.validate(), Err(Error::ArrayShape { array, .. }) if array == "pi"));
        let mut d = small();
        d.jacobian = Some(Stack::zeros(2, 2, 1));
        assert!(
            matches!(d.validate(), Err(Error::ArrayShape { array, .. }) if array == "jacobian")
        );
        let mut d = small();
        d.u.as_mut_slice()[1] = f64::NAN;
        assert!(
            matches!(d.validate(), Err(Error::NonFinite { array, index: 1, .. }) if array == "u")
        );
        let mut d = small();
        d.group = Some(vec![0, -1, 0]);
        assert!(matches!(d.validate(), Err(Error::InvalidGroup { index: 1, .. })));
        let mut d = small();
        d.group = Some(vec![0, 1]);
        assert!(matches!(d.validate(), Err(Error::ArrayShape { array, .. }) if array == "group"));
    }

    #[test]
    fn holding_out_groups_takes_the_highest_ids_whole() {
        let mut d = small();
        d.group = Some(vec![2, 0, 5]);
        let split = d.hold_out_groups(1).unwrap();
        assert_eq!(split.test.group, Some(vec![5]));
        assert_eq!(split.train.group, Some(vec![2, 0]));
        assert_eq!(split.train.x.as_slice(), &[0., 1., 2., 3.]);
        for bad in [0, 3, 4] {
            assert!(matches!(
                d.hold_out_groups(bad),
                Err(Error::InvalidSplit { groups: 3, held_out }) if held_out == bad
            ));
        }
    }

    #[test]
    fn a_recording_has_stamps_and_no_jacobian_until_one_is_added() {
        let mut d = Dataset::from_states(Matrix::zeros(3, 2), Matrix::zeros(3, 2)).unwrap();
        assert!(matches!(d.jacobian(), Err(Error::MissingArray { array }) if array == "jacobian"));
        assert_eq!(d.jacobian_rows(), 0);
        d.t = Some(vec![0.0, 0.01, 0.02]);
        d.validate().unwrap();
        d.t = Some(vec![0.0, 0.01]);
        assert!(matches!(d.validate(), Err(Error::ArrayShape { array, .. }) if array == "t"));
        d.t = Some(vec![0.0, f64::NAN, 0.02]);
        assert!(
            matches!(d.validate(), Err(Error::NonFinite { array, index: 1, .. }) if array == "t")
        );
        d.t = None;
        d.jacobian = Some(Stack::zeros(3, 0, 2));
        assert!(
            matches!(d.validate(), Err(Error::ArrayShape { array, .. }) if array == "jacobian")
        );
    }

    #[test]
    fn validate_checks_lambda_against_groups_and_jacobian() {
        let mut d = small();
        d.lambda = Some(Stack::zeros(2, 1, 2));
        d.validate().unwrap();
        d.lambda = Some(Stack::zeros(1, 1, 2));
        assert!(matches!(d.validate(), Err(Error::InvalidGroup { index: 0, .. })));
        d.lambda = Some(Stack::zeros(2, 1, 3));
        assert!(matches!(d.validate(), Err(Error::ArrayShape { array, .. }) if array == "lambda"));
    }
}
