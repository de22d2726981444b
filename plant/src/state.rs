//! The car's state in global coordinates, and its conversion to the model's path state.

use model::track::{Path, Pose, wrap_to_pi};
use model::vehicle::{NX, ix};

/// Number of global states.
pub const NG: usize = 8;

/// The car in global coordinates (SI units, angles counter-clockwise).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct CarState {
    /// Position of the centre of gravity, east \[m\].
    pub x: f64,
    /// Position of the centre of gravity, north \[m\].
    pub y: f64,
    /// Body heading `ψ` \[rad\] (not wrapped: it keeps counting over laps).
    pub psi: f64,
    /// Yaw rate `r = ψ̇` [rad/s].
    pub r: f64,
    /// Speed `v` of the centre of gravity [m/s].
    pub v: f64,
    /// Sideslip `β` \[rad\]: the velocity points along the course `ψ + β`.
    pub beta: f64,
    /// Rear wheelspeed `ω_r` [rad/s].
    pub omega_r: f64,
    /// Load transferred from the front to the rear axle `ΔF_z` \[N\].
    pub d_fz: f64,
}

impl CarState {
    /// Driving straight ahead at speed `v` [m/s] from `pose`, wheels rolling freely
    /// (`ω_r = v / r_w`, with the wheel radius `r_w` \[m\]), no yaw, no sideslip, no load transfer.
    pub fn free_rolling(pose: Pose, v: f64, r_w: f64) -> Self {
        Self {
            x: pose.x,
            y: pose.y,
            psi: pose.psi,
            v,
            omega_r: v / r_w,
            ..Self::default()
        }
    }

    /// Direction of the velocity, `ψ + β` \[rad\].
    pub fn course(&self) -> f64 {
        self.psi + self.beta
    }

    /// As an array `(x, y, ψ, r, v, β, ω_r, ΔF_z)`.
    pub fn to_array(&self) -> [f64; NG] {
        [
            self.x,
            self.y,
            self.psi,
            self.r,
            self.v,
            self.beta,
            self.omega_r,
            self.d_fz,
        ]
    }

    /// From an array `(x, y, ψ, r, v, β, ω_r, ΔF_z)`.
    pub fn from_array(a: &[f64; NG]) -> Self {
        let [x, y, psi, r, v, beta, omega_r, d_fz] = *a;
        Self {
            x,
            y,
            psi,
            r,
            v,
            beta,
            omega_r,
            d_fz,
        }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|c| c.is_finite())
    }

    /// The model's time-domain state `(r, v, β, ω_r, ΔF_z, e, Δφ, s)` relative to `path`
    /// (see `model::vehicle::ix`): `s` \[m\] and `e` \[m\] from [`Path::project`] with `hint_s`,
    /// `Δφ = wrap_to_pi(ψ + β − ψ_path(s))` \[rad\].
    pub fn to_path_state(&self, path: &Path, hint_s: Option<f64>) -> [f64; NX] {
        let (s, e, d_phi) = path.frenet(self.x, self.y, self.course(), hint_s);
        let mut x = [0.0; NX];
        x[ix::R] = self.r;
        x[ix::V] = self.v;
        x[ix::BETA] = self.beta;
        x[ix::OMEGA_R] = self.omega_r;
        x[ix::D_FZ] = self.d_fz;
        x[ix::E] = e;
        x[ix::D_PHI] = d_phi;
        x[ix::S] = s;
        x
    }

    /// The global state of the model's time-domain state `x = (r, v, β, ω_r, ΔF_z, e, Δφ, s)`
    /// relative to `path`: the pose at `(s, e)`, and `ψ = ψ_path(s) + Δφ − β` \[rad\] on the
    /// path's heading branch (add multiples of 2π to continue a lap count).
    pub fn from_path_state(path: &Path, x: &[f64; NX]) -> Self {
        let pose = path.pose(x[ix::S], x[ix::E]);
        Self {
            x: pose.x,
            y: pose.y,
            psi: pose.psi + x[ix::D_PHI] - x[ix::BETA],
            r: x[ix::R],
            v: x[ix::V],
            beta: x[ix::BETA],
            omega_r: x[ix::OMEGA_R],
            d_fz: x[ix::D_FZ],
        }
    }

    /// Body heading wrapped into `[−π, π]` \[rad\].
    pub fn psi_wrapped(&self) -> f64 {
        wrap_to_pi(self.psi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::Track;

    #[test]
    fn path_state_round_trips() {
        let track = Track::oval();
        let path = &track.centerline;
        for (s, e, d_phi) in [(3.0, 1.5, 0.05), (230.0, -4.0, -0.1), (601.0, 5.5, 0.2)] {
            let mut x = [0.0; NX];
            x[ix::R] = 0.4;
            x[ix::V] = 25.0;
            x[ix::BETA] = -0.03;
            x[ix::OMEGA_R] = 71.0;
            x[ix::D_FZ] = 350.0;
            x[ix::E] = e;
            x[ix::D_PHI] = d_phi;
            x[ix::S] = s;
            let car = CarState::from_path_state(path, &x);
            assert!((car.course() - path.heading(s) - d_phi).abs() < 1e-12);
            for hint in [None, Some(s + 0.3)] {
                let back = car.to_path_state(path, hint);
                for i in 0..NX {
                    assert!(
                        (back[i] - x[i]).abs() < 1e-8,
                        "s = {s}, state {i}: {back:?}"
                    );
                }
            }
        }
    }
}
