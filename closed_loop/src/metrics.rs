//! The extremes a run is judged by: top speed, smallest margin to the track edge and largest
//! sideslip. The runner accumulates them at the plant rate; [`Extremes::of_trace`] computes the
//! same from a recorded trace.

use crate::runner::TraceSample;

/// Running extremes of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extremes {
    /// Largest speed [m/s].
    pub top_speed_mps: f64,
    /// Smallest distance of the CG to the nearer track edge, `half_width − |n|` \[m\]
    /// (negative: off track; +∞ before the first observation).
    pub min_margin_m: f64,
    /// Largest sideslip magnitude `|β|` \[rad\].
    pub max_abs_beta_rad: f64,
}

impl Default for Extremes {
    fn default() -> Self {
        Self::new()
    }
}

impl Extremes {
    /// Nothing observed yet.
    pub fn new() -> Self {
        Self {
            top_speed_mps: 0.0,
            min_margin_m: f64::INFINITY,
            max_abs_beta_rad: 0.0,
        }
    }

    /// Take in one instant: speed `v` [m/s], sideslip `beta` \[rad\], lateral offset `n` from the
    /// centerline \[m\] on a track of half-width `half_width` \[m\].
    pub fn observe(&mut self, v: f64, beta: f64, n: f64, half_width: f64) {
        self.top_speed_mps = self.top_speed_mps.max(v);
        self.max_abs_beta_rad = self.max_abs_beta_rad.max(beta.abs());
        self.min_margin_m = self.min_margin_m.min(half_width - n.abs());
    }

    /// The extremes over a trace on a track of half-width `half_width` \[m\].
    pub fn of_trace(trace: &[TraceSample], half_width: f64) -> Self {
        let mut e = Self::new();
        for t in trace {
            e.observe(t.v_mps, t.beta_rad, t.n_m, half_width);
        }
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(v: f64, beta: f64, n: f64) -> TraceSample {
        TraceSample {
            t_s: 0.0,
            s_m: 0.0,
            x_m: 0.0,
            y_m: 0.0,
            n_m: n,
            v_mps: v,
            beta_rad: beta,
            r_radps: 0.0,
            delta_rad: 0.0,
            tau_comb_r_nm: 0.0,
            tau_brake_f_nm: 0.0,
        }
    }

    #[test]
    fn extremes_of_a_synthetic_trace() {
        // Widest to the right (n = −5.2 m) and largest slip to the right (β = −0.21 rad); the
        // left side comes close but not as close.
        let trace = [
            sample(30.0, 0.02, 0.0),
            sample(41.5, 0.15, 4.9),
            sample(38.0, -0.21, -5.2),
            sample(35.0, 0.1, 1.0),
        ];
        let e = Extremes::of_trace(&trace, 6.0);
        assert_eq!(e.top_speed_mps, 41.5);
        assert!((e.min_margin_m - 0.8).abs() < 1e-12, "{}", e.min_margin_m);
        assert_eq!(e.max_abs_beta_rad, 0.21);
        // Off the track the margin goes negative.
        let off = Extremes::of_trace(&[sample(20.0, 0.0, 6.4)], 6.0);
        assert!((off.min_margin_m + 0.4).abs() < 1e-12);
        assert_eq!(Extremes::of_trace(&[], 6.0).min_margin_m, f64::INFINITY);
    }
}
