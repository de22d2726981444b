//! A simulated inertial navigation system: the car's true state as the INS would report it
//! (global pose, body-frame velocities, yaw rate, rear wheelspeed, load transfer), with
//! optional seeded white noise. It stands where the OxTS unit stands in the paper's car.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use shared_types::{Header, InsSample, InsValid, Source};

use crate::state::CarState;

/// Standard deviations of the INS noise (zero: exact).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InsNoise {
    /// Position \[m\].
    pub position_m: f64,
    /// Heading \[rad\].
    pub heading_rad: f64,
    /// Body velocities [m/s].
    pub velocity_mps: f64,
    /// Yaw rate [rad/s].
    pub yaw_rate_radps: f64,
    /// Rear wheelspeed [rad/s].
    pub wheel_radps: f64,
}

impl InsNoise {
    /// Whether every deviation is finite and non-negative.
    pub fn is_valid(&self) -> bool {
        [
            self.position_m,
            self.heading_rad,
            self.velocity_mps,
            self.yaw_rate_radps,
            self.wheel_radps,
        ]
        .iter()
        .all(|v| v.is_finite() && *v >= 0.0)
    }
}

/// The INS: numbers its samples and adds seeded noise. Allocation-free after `new`.
#[derive(Debug)]
pub struct Ins {
    seq: u64,
    noise: InsNoise,
    rng: StdRng,
}

impl Ins {
    /// An INS with `noise` drawn from a generator seeded with `seed`.
    pub fn new(noise: InsNoise, seed: u64) -> Self {
        Self {
            seq: 0,
            noise,
            rng: StdRng::seed_from_u64(seed),
        }
    }

    /// A zero-mean normal draw with deviation `sigma` (Box–Muller; exact zero when `sigma = 0`).
    fn gauss(&mut self, sigma: f64) -> f64 {
        if sigma == 0.0 {
            return 0.0;
        }
        let u1: f64 = self.rng.random_range(f64::MIN_POSITIVE..1.0);
        let u2: f64 = self.rng.random_range(0.0..1.0);
        sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// The sample of `car` at monotonic time `stamp_ns`.
    pub fn sample(&mut self, car: &CarState, stamp_ns: u64) -> InsSample {
        self.seq += 1;
        let n = self.noise;
        let (sb, cb) = car.beta.sin_cos();
        InsSample {
            header: Header::new(Source::Ins, self.seq, stamp_ns),
            x_m: car.x + self.gauss(n.position_m),
            y_m: car.y + self.gauss(n.position_m),
            heading_rad: car.psi + self.gauss(n.heading_rad),
            vx_mps: car.v * cb + self.gauss(n.velocity_mps),
            vy_mps: car.v * sb + self.gauss(n.velocity_mps),
            yaw_rate_radps: car.r + self.gauss(n.yaw_rate_radps),
            omega_r_radps: car.omega_r + self.gauss(n.wheel_radps),
            d_fz_n: car.d_fz,
            valid: InsValid::ALL,
            reserved: [0; 4],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::track::Pose;

    #[test]
    fn exact_ins_reports_the_true_state() {
        let car = CarState {
            beta: 0.05,
            ..CarState::free_rolling(
                Pose {
                    x: 3.0,
                    y: 4.0,
                    psi: 0.2,
                },
                20.0,
                0.36,
            )
        };
        let mut ins = Ins::new(InsNoise::default(), 1);
        let s = ins.sample(&car, 1_000);
        assert_eq!((s.x_m, s.y_m, s.heading_rad), (3.0, 4.0, 0.2));
        assert!((s.vx_mps.hypot(s.vy_mps) - 20.0).abs() < 1e-12);
        assert!((s.vy_mps.atan2(s.vx_mps) - 0.05).abs() < 1e-12);
        assert_eq!(s.header.seq, 1);
        assert!(s.validate().is_ok());
    }

    #[test]
    fn noise_is_seeded_and_has_the_stated_spread() {
        let car = CarState::free_rolling(Pose::default(), 20.0, 0.36);
        let noise = InsNoise {
            position_m: 0.1,
            ..InsNoise::default()
        };
        let (mut a, mut b) = (Ins::new(noise, 7), Ins::new(noise, 7));
        let mut sum2 = 0.0;
        for k in 0..4000 {
            let (sa, sb) = (a.sample(&car, k), b.sample(&car, k));
            assert_eq!(sa, sb, "same seed, same samples");
            sum2 += sa.x_m * sa.x_m;
        }
        let sd = (sum2 / 4000.0).sqrt();
        assert!((sd - 0.1).abs() < 0.01, "sample deviation {sd}");
    }
}
