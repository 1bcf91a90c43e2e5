//! Learning unconstrained null-space policies from constrained demonstrations
//! (Armesto et al., *Efficient Learning of Constraints and Generic Null Space Policies*,
//! ICRA 2017, Section IV).
//!
//! Demonstrations recorded under different constraints show only projections of one
//! policy, `ns_u_n = N(x_n) pi(x_n)`. This crate recovers `pi` as a locally weighted linear
//! model (eq. 18-19):
//!
//! * [`mod@kmeans`]: k-means++ seeded, restarted k-means with Hamerly's bounds, which places
//!   the centres `c_m` of the receptive fields;
//! * [`fields`]: Gaussian receptive fields `w_m(x) = exp(-1/2 (x-c_m)ᵀ D⁻¹ (x-c_m))` with a
//!   diagonal `D` from the data spread and the paper's allocation rule (every training
//!   sample gets weight >= 0.7 from some model, Section V-B);
//! * [`policy`]: one weighted least-squares fit per local model, either through each
//!   sample's learned projector `N̂_n` (**CPL**, eq. 17, giving LWCPL) or through
//!   `P_n = û_n û_nᵀ` (**CCL**, LWCCL), CCL's samples counted equally or weighted by
//!   `|u_n|^2` ([`CclWeighting`]); allocation-free prediction; versioned, checksummed
//!   files;
//! * [`select`]: the ridge, width and model family chosen by cross-validation (with CCL's
//!   samples weighted by default).
//!
//! The crate computes sequentially and every type is `Send + Sync`; callers parallelise
//! (e.g. one trial per rayon task). The optional parallel paths (`parallel: true` in
//! [`KMeansParams`] and [`PolicyParams`]) give bit-identical results whatever the number of
//! threads.
//!
//! # Example
//! A linear policy on a 2-D state, observed through a different rank-1 projector at every
//! sample, recovered by CPL with the true projectors:
//! ```
//! use faer::Mat;
//! use nullspace_data::StackRef;
//! use nullspace_policy::{Allocation, FieldParams, PolicyParams, Projection, ReceptiveFields};
//!
//! let n = 200;
//! let x = Mat::from_fn(n, 2, |i, j| ((i * (j + 3)) as f64 * 0.37).sin());
//! let pi = |x: &[f64]| [x[0] - 2.0 * x[1] + 0.5, 3.0 * x[0] + x[1]];
//! let mut projectors = Vec::new();
//! let mut ns_u = Mat::zeros(n, 2);
//! for i in 0..n {
//!     // N = I - a aᵀ for a unit constraint direction a (eq. 2).
//!     let t = i as f64 * 0.7;
//!     let a = [t.cos(), t.sin()];
//!     let nmat = [1.0 - a[0] * a[0], -a[0] * a[1], -a[1] * a[0], 1.0 - a[1] * a[1]];
//!     let p = pi(&[x[(i, 0)], x[(i, 1)]]);
//!     ns_u[(i, 0)] = nmat[0] * p[0] + nmat[1] * p[1];
//!     ns_u[(i, 1)] = nmat[2] * p[0] + nmat[3] * p[1];
//!     projectors.extend_from_slice(&nmat);
//! }
//! let fields = ReceptiveFields::allocate(
//!     x.as_ref(),
//!     &FieldParams { allocation: Allocation::Fixed { models: 4 }, ..Default::default() },
//! )?;
//! let projectors = StackRef::new(&projectors, n, 2, 2)?;
//! let params = PolicyParams { ridge: 1e-12, ..Default::default() };
//! let policy = params.fit(x.as_ref(), ns_u.as_ref(), Projection::Cpl(projectors), &fields)?.policy;
//! let mut out = [0.0; 2];
//! policy.predict_into(&[0.3, -0.2], &mut out)?;
//! let want = pi(&[0.3, -0.2]);
//! assert!((out[0] - want[0]).abs() < 1e-6 && (out[1] - want[1]).abs() < 1e-6);
//! # Ok::<(), nullspace_policy::Error>(())
//! ```
#![warn(missing_docs)]
// `!(v >= 0.0)` is deliberate: it also rejects NaN parameters.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Index loops mirror the subscripts of the equations (a, b over actions, i, j over phi).
#![allow(clippy::needless_range_loop)]

mod error;
pub mod fields;
mod global;
mod kdtree;
pub mod kmeans;
mod lanes;
pub mod policy;
pub mod select;

pub use error::{Error, Result};
pub use fields::{Allocation, FieldParams, FieldReport, ReceptiveFields, WeightTable, WidthRule};
pub use kmeans::{kmeans, KMeans, KMeansParams};
pub use policy::{
    fit_shared, CclWeighting, ModelReport, Policy, PolicyFit, PolicyMethod, PolicyModel,
    PolicyParams, PolicyReport, PolicyTiming, Projection, SharedFit,
};
pub use select::{Candidate, FoldUnit, SelectionParams, SelectionReport, SelectionRule};

#[cfg(test)]
mod tests {
    fn is_send_sync<T: Send + Sync>() {}

    #[test]
    fn public_types_are_send_and_sync() {
        is_send_sync::<super::Policy>();
        is_send_sync::<super::ReceptiveFields>();
        is_send_sync::<super::KMeans>();
        is_send_sync::<super::Error>();
    }
}
