//! Smooth random signals: how a person's radius, rate, centre and residual drift.

use rand::Rng;

/// Sinusoids per signal: enough to look irregular over a demonstration, few enough to
/// stay cheap to evaluate at every integration stage.
const COMPONENTS: usize = 3;

/// `s(t) = sqrt(2 / K) sum_k sin(w_k t + phi_k)`, `K` = 3 sinusoids with frequencies drawn
/// uniformly in a band and uniform phases: zero mean, unit mean square over a long
/// window, bounded by `sqrt(2 K)`, and infinitely smooth, so it can be evaluated exactly at
/// any integration stage (a filtered white noise would tie it to the step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SmoothSignal {
    omega: [f64; COMPONENTS],
    phase: [f64; COMPONENTS],
}

impl SmoothSignal {
    /// A signal with frequencies in `band = [f_lo, f_hi]` (Hz).
    pub(crate) fn draw(rng: &mut impl Rng, band: [f64; 2]) -> Self {
        let mut s = Self { omega: [0.0; COMPONENTS], phase: [0.0; COMPONENTS] };
        for k in 0..COMPONENTS {
            let f = if band[1] > band[0] { rng.random_range(band[0]..band[1]) } else { band[0] };
            s.omega[k] = std::f64::consts::TAU * f;
            s.phase[k] = rng.random_range(0.0..std::f64::consts::TAU);
        }
        s
    }

    /// The zero signal (a placeholder before a draw).
    pub(crate) fn flat() -> Self {
        Self { omega: [0.0; COMPONENTS], phase: [0.0; COMPONENTS] }
    }

    pub(crate) fn value(&self, t: f64) -> f64 {
        let sum: f64 = self.omega.iter().zip(&self.phase).map(|(w, p)| (w * t + p).sin()).sum();
        sum * (2.0 / COMPONENTS as f64).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn zero_mean_unit_mean_square_and_bounded() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut mean, mut square, mut n) = (0.0, 0.0, 0.0);
        for _ in 0..200 {
            let s = SmoothSignal::draw(&mut rng, [0.2, 1.0]);
            for i in 0..2000 {
                let v = s.value(i as f64 * 0.05);
                assert!(v.abs() <= (2.0 * COMPONENTS as f64).sqrt() + 1e-12);
                mean += v;
                square += v * v;
                n += 1.0;
            }
        }
        assert!((mean / n).abs() < 0.05, "mean {}", mean / n);
        assert!((square / n - 1.0).abs() < 0.05, "mean square {}", square / n);
    }

    #[test]
    fn band_bounds_the_slope() {
        // |s'| <= sqrt(2/K) K 2 pi f_hi: a band in Hz is a bound on how fast it drifts.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let s = SmoothSignal::draw(&mut rng, [0.1, 0.5]);
        let bound =
            (2.0 / COMPONENTS as f64).sqrt() * COMPONENTS as f64 * std::f64::consts::TAU * 0.5;
        let h = 1e-4;
        for i in 0..1000 {
            let t = i as f64 * 0.01;
            let slope = (s.value(t + h) - s.value(t - h)) / (2.0 * h);
            assert!(slope.abs() <= bound * (1.0 + 1e-6));
        }
    }
}
