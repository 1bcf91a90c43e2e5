//! The result of a read: [`Recording`], and the steps shared by the MCAP and CSV readers.

use crate::{differentiate, Error, ImportParams, Smoothing, VelocitySource};

/// A step between consecutive stamps more than `gap_factor` times the median step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gap {
    /// Time of the sample before the gap (as in [`Recording::t`]).
    pub at: f64,
    /// The step in seconds.
    pub step: f64,
}

/// Where [`Recording::velocities`] came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum VelocityOrigin {
    /// The messages' own `velocity` fields.
    Recorded,
    /// Differentiated positions ([`differentiate`]) with this smoothing.
    Differentiated(Smoothing),
}

/// A recording of N samples of n joints, sorted by time.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// Time of each sample in seconds (N,), strictly increasing: from the first message's
    /// header stamp for MCAP (see [`start_ns`](Self::start_ns)), as written for CSV.
    pub t: Vec<f64>,
    /// The n joints, in column order.
    pub joint_names: Vec<String>,
    /// Joint positions, N x n row-major.
    pub positions: Vec<f64>,
    /// Joint velocities, N x n row-major.
    pub velocities: Vec<f64>,
    /// Where the velocities came from.
    pub velocity_source: VelocityOrigin,
    /// The first sample's header stamp in nanoseconds since the epoch (MCAP only).
    pub start_ns: Option<i64>,
    /// Joint names in the recording that are not in the joint order (ignored), sorted.
    pub ignored_joints: Vec<String>,
    /// The median step between stamps (`None` for a single sample).
    pub median_period: Option<f64>,
    /// Steps longer than `gap_factor` x the median (only ever non-empty with `allow_gaps`).
    pub gaps: Vec<Gap>,
}

impl Recording {
    /// Number of samples N.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether there are no samples (never true for a successful read).
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Number of joints n.
    pub fn dof(&self) -> usize {
        self.joint_names.len()
    }

    /// The sampling rate `1 / median_period` in Hz.
    pub fn rate_hz(&self) -> Option<f64> {
        self.median_period.map(|p| 1.0 / p)
    }
}

/// Where recorded velocities are missing, for [`Error::NoVelocity`].
#[derive(Clone, Copy, Debug)]
pub(crate) enum MissingVelocity {
    /// Every sample has them.
    None,
    /// This message (file order) has none.
    Message(usize),
    /// A CSV holds positions only.
    Csv,
}

/// What a reader collected, sorted by time with strictly increasing stamps.
#[derive(Debug)]
pub(crate) struct Samples {
    pub t: Vec<f64>,
    pub joint_names: Vec<String>,
    pub positions: Vec<f64>,
    /// Recorded velocities, meaningful only when `missing` is `None`.
    pub velocities: Vec<f64>,
    pub missing: MissingVelocity,
    pub start_ns: Option<i64>,
    pub ignored_joints: Vec<String>,
}

/// Checks gaps and picks or computes the velocities.
pub(crate) fn finish(s: Samples, params: &ImportParams) -> Result<Recording, Error> {
    let n = s.t.len();
    let mut steps: Vec<f64> = s.t.windows(2).map(|w| w[1] - w[0]).collect();
    let median_period = if steps.is_empty() {
        None
    } else {
        let mid = steps.len() / 2;
        Some(*steps.select_nth_unstable_by(mid, f64::total_cmp).1)
    };
    let mut gaps = Vec::new();
    if let Some(median) = median_period {
        for (w, i) in s.t.windows(2).zip(0..) {
            let step = w[1] - w[0];
            if step > params.gap_factor * median {
                if !params.allow_gaps {
                    return Err(Error::Gap { at: s.t[i], step, median, factor: step / median });
                }
                gaps.push(Gap { at: s.t[i], step });
            }
        }
    }
    let recorded = match (params.velocity, s.missing) {
        (VelocitySource::Differentiate, _) => false,
        (VelocitySource::Auto, missing) => matches!(missing, MissingVelocity::None),
        (VelocitySource::Recorded, MissingVelocity::None) => true,
        (VelocitySource::Recorded, MissingVelocity::Message(index)) => {
            return Err(Error::NoVelocity { index })
        }
        (VelocitySource::Recorded, MissingVelocity::Csv) => {
            return Err(Error::Param {
                name: "velocity",
                problem: "a CSV file holds positions only; differentiate them".into(),
            })
        }
    };
    let (velocities, velocity_source) = if recorded {
        (s.velocities, VelocityOrigin::Recorded)
    } else {
        let dof = s.joint_names.len();
        if n < 2 {
            return Err(Error::TooFewSamples { found: n });
        }
        // The readers sort the stamps and refuse repeats, and the parameters are checked:
        // what is left to fail is named by the data crate's message.
        let v = differentiate(&s.t, &s.positions, dof, params.smoothing)
            .map_err(|e| Error::Param { name: "smoothing", problem: e.to_string() })?;
        (v, VelocityOrigin::Differentiated(params.smoothing))
    };
    debug_assert_eq!(velocities.len(), n * s.joint_names.len());
    Ok(Recording {
        t: s.t,
        joint_names: s.joint_names,
        positions: s.positions,
        velocities,
        velocity_source,
        start_ns: s.start_ns,
        ignored_joints: s.ignored_joints,
        median_period,
        gaps,
    })
}
