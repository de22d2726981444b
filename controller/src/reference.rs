//! The reference the MPC plans against: curvature of its path, reference states and
//! controls `(x_ref, u_ref)` and the lateral bounds `(e_min, e_max)`, all as functions of the
//! path's arc length `s` on a closed lap (paper §III, DESIGN.md §3).
//!
//! Stored as samples on a uniform periodic grid and interpolated linearly; evaluation is
//! allocation-free.

use std::path::Path as FsPath;

use model::track::{Path, PathError, PathSample};
use model::{NU, NX, TireParams};
use serde::{Deserialize, Serialize};

/// Periodic reference samples on a uniform grid `s_j = j · L / n`, `j = 0..n`.
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    /// Lap length `L` [m].
    lap_m: f64,
    /// Path curvature `κ_ref(s_j)` [1/m].
    kappa: Vec<f64>,
    /// Reference states `x_ref(s_j)` (the time entry is the lap time at `s_j` [s]).
    x_ref: Vec<[f64; NX]>,
    /// Reference controls `u_ref(s_j)`.
    u_ref: Vec<[f64; NU]>,
    /// Lower lateral bound `e_min(s_j)` [m].
    e_min: Vec<f64>,
    /// Upper lateral bound `e_max(s_j)` [m].
    e_max: Vec<f64>,
}

/// Why reference samples are unusable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ReferenceError {
    #[error("reference needs at least 4 samples and equal-length arrays")]
    Shape,
    #[error("reference lap length must be positive and finite")]
    Length,
    #[error("reference holds a non-finite number")]
    NonFinite,
    #[error("reference bounds must satisfy e_min < e_max everywhere")]
    Bounds,
}

/// A point of the reference, interpolated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefPoint {
    pub kappa: f64,
    pub x: [f64; NX],
    pub u: [f64; NU],
    pub e_min: f64,
    pub e_max: f64,
}

impl Reference {
    /// Build from samples on the uniform grid `s_j = j L / n` (`n` = number of samples).
    pub fn new(
        lap_m: f64,
        kappa: Vec<f64>,
        x_ref: Vec<[f64; NX]>,
        u_ref: Vec<[f64; NU]>,
        e_min: Vec<f64>,
        e_max: Vec<f64>,
    ) -> Result<Self, ReferenceError> {
        let n = kappa.len();
        if n < 4 || [x_ref.len(), u_ref.len(), e_min.len(), e_max.len()] != [n; 4] {
            return Err(ReferenceError::Shape);
        }
        if !(lap_m.is_finite() && lap_m > 0.0) {
            return Err(ReferenceError::Length);
        }
        let finite = kappa
            .iter()
            .chain(&e_min)
            .chain(&e_max)
            .all(|v| v.is_finite())
            && x_ref.iter().flatten().all(|v| v.is_finite())
            && u_ref.iter().flatten().all(|v| v.is_finite());
        if !finite {
            return Err(ReferenceError::NonFinite);
        }
        if e_min.iter().zip(&e_max).any(|(lo, hi)| lo >= hi) {
            return Err(ReferenceError::Bounds);
        }
        Ok(Self {
            lap_m,
            kappa,
            x_ref,
            u_ref,
            e_min,
            e_max,
        })
    }

    /// Lap length `L` \[m\].
    pub fn lap_m(&self) -> f64 {
        self.lap_m
    }

    /// Number of grid samples.
    pub fn samples(&self) -> usize {
        self.kappa.len()
    }

    /// Grid spacing \[m\].
    pub fn grid_m(&self) -> f64 {
        self.lap_m / self.samples() as f64
    }

    /// `s` wrapped into `[0, L)`.
    pub fn wrap(&self, s: f64) -> f64 {
        let w = s.rem_euclid(self.lap_m);
        if w >= self.lap_m { 0.0 } else { w }
    }

    /// Grid index below `s` and the interpolation weight of the next sample.
    fn locate(&self, s: f64) -> (usize, usize, f64) {
        let n = self.samples();
        let pos = self.wrap(s) / self.grid_m();
        let j = (pos.floor() as usize).min(n - 1);
        (j, (j + 1) % n, pos - j as f64)
    }

    /// Curvature `κ_ref(s)` [1/m].
    pub fn kappa(&self, s: f64) -> f64 {
        let (j, j1, w) = self.locate(s);
        self.kappa[j] * (1.0 - w) + self.kappa[j1] * w
    }

    /// Everything at `s`. The time entry of `x` is left at the lower sample's value plus
    /// the linear part within the interval (lap time wraps at `s = 0`).
    pub fn at(&self, s: f64) -> RefPoint {
        let (j, j1, w) = self.locate(s);
        let lerp = |a: f64, b: f64| a * (1.0 - w) + b * w;
        let mut x = [0.0; NX];
        for (i, xi) in x.iter_mut().enumerate() {
            *xi = lerp(self.x_ref[j][i], self.x_ref[j1][i]);
        }
        let mut u = [0.0; NU];
        for (i, ui) in u.iter_mut().enumerate() {
            *ui = lerp(self.u_ref[j][i], self.u_ref[j1][i]);
        }
        RefPoint {
            kappa: lerp(self.kappa[j], self.kappa[j1]),
            x,
            u,
            e_min: lerp(self.e_min[j], self.e_min[j1]),
            e_max: lerp(self.e_max[j], self.e_max[j1]),
        }
    }
}

/// The shipped reference, `config/reference/racing_line.json` (made by `ramp racing-line`).
pub const BUILTIN_REFERENCE_JSON: &str = include_str!("../../config/reference/racing_line.json");

/// Identifies a reference file.
pub const REFERENCE_FORMAT: &str = "ramp-reference";
/// The reference file format this build reads and writes.
pub const REFERENCE_VERSION: u32 = 1;

/// The versioned reference file of DESIGN.md §3: the racing line as a path (position,
/// heading, curvature), the reference states and controls, and the track edges measured along
/// the path's left normal, all on one uniform grid of the path's arc length.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceFile {
    /// Always [`REFERENCE_FORMAT`].
    pub format: String,
    /// Format version, [`REFERENCE_VERSION`].
    pub version: u32,
    /// Arc length of the closed path \[m\].
    pub lap_m: f64,
    /// Lap time of the line \[s\].
    pub lap_time_s: f64,
    /// Tire parameters it was computed for, `(μ_f, μ_r, C_f, C_r)`.
    pub theta: [f64; 4],
    /// Path samples at `s_j = j · lap / n`: position \[m\], heading \[rad\], curvature [1/m].
    pub x_m: Vec<f64>,
    pub y_m: Vec<f64>,
    pub heading_rad: Vec<f64>,
    pub kappa_per_m: Vec<f64>,
    /// Reference states `(r, v, β, ω_r, ΔF_z, e, Δφ, t)` and controls `(δ, τ_comb,r, τ_brakes,f)`.
    pub x_ref: Vec<[f64; NX]>,
    pub u_ref: Vec<[f64; NU]>,
    /// Distance along the left normal to the left track edge (> 0) and right edge (< 0) \[m\].
    pub edge_left_m: Vec<f64>,
    pub edge_right_m: Vec<f64>,
}

/// Why a reference file is unusable.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceFileError {
    #[error("{file}: cannot read or write: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: not a reference file: {message}")]
    Parse { file: String, message: String },
    #[error(
        "{file}: format `{format}` version {version}, expected `{REFERENCE_FORMAT}` version {REFERENCE_VERSION}"
    )]
    Version {
        file: String,
        format: String,
        version: u32,
    },
    #[error("{file}: {0}", file = .1)]
    Path(PathError, String),
    #[error("{file}: {0}", file = .1)]
    Samples(ReferenceError, String),
}

impl ReferenceFile {
    /// A file of `samples` zero samples.
    pub fn empty(samples: usize, lap_m: f64, lap_time_s: f64, theta: TireParams) -> Self {
        Self {
            format: REFERENCE_FORMAT.to_owned(),
            version: REFERENCE_VERSION,
            lap_m,
            lap_time_s,
            theta: theta.to_array(),
            x_m: vec![0.0; samples],
            y_m: vec![0.0; samples],
            heading_rad: vec![0.0; samples],
            kappa_per_m: vec![0.0; samples],
            x_ref: vec![[0.0; NX]; samples],
            u_ref: vec![[0.0; NU]; samples],
            edge_left_m: vec![0.0; samples],
            edge_right_m: vec![0.0; samples],
        }
    }

    /// Write sample `j`.
    pub fn set_sample(
        &mut self,
        j: usize,
        x: f64,
        y: f64,
        heading: f64,
        kappa: f64,
        x_ref: [f64; NX],
        u_ref: [f64; NU],
        edge_left: f64,
        edge_right: f64,
    ) {
        self.x_m[j] = x;
        self.y_m[j] = y;
        self.heading_rad[j] = heading;
        self.kappa_per_m[j] = kappa;
        self.x_ref[j] = x_ref;
        self.u_ref[j] = u_ref;
        self.edge_left_m[j] = edge_left;
        self.edge_right_m[j] = edge_right;
    }

    /// Number of samples.
    pub fn samples(&self) -> usize {
        self.x_m.len()
    }

    /// Parse JSON text; `file` names it in errors.
    pub fn from_json(file: &str, text: &str) -> Result<Self, ReferenceFileError> {
        let f: Self = serde_json::from_str(text).map_err(|e| ReferenceFileError::Parse {
            file: file.to_owned(),
            message: e.to_string(),
        })?;
        if f.format != REFERENCE_FORMAT || f.version != REFERENCE_VERSION {
            return Err(ReferenceFileError::Version {
                file: file.to_owned(),
                format: f.format,
                version: f.version,
            });
        }
        // Build both views once so a bad file fails here, not in the loop.
        f.path(file)?;
        f.reference(file, 0.0)?;
        Ok(f)
    }

    /// The shipped racing line.
    pub fn builtin() -> Self {
        Self::from_json(
            "config/reference/racing_line.json (built in)",
            BUILTIN_REFERENCE_JSON,
        )
        .expect("the shipped reference is valid (tested)")
    }

    /// Load a reference file.
    pub fn load(path: &FsPath) -> Result<Self, ReferenceFileError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ReferenceFileError::Io {
            file: file.clone(),
            source,
        })?;
        Self::from_json(&file, &text)
    }

    /// Write as JSON.
    pub fn save(&self, path: &FsPath) -> Result<(), ReferenceFileError> {
        let text = serde_json::to_string(self).expect("plain data serializes");
        std::fs::write(path, text + "\n").map_err(|source| ReferenceFileError::Io {
            file: path.display().to_string(),
            source,
        })
    }

    /// The racing line as a [`Path`].
    pub fn path(&self, file: &str) -> Result<Path, ReferenceFileError> {
        let samples: Vec<PathSample> = (0..self.samples())
            .map(|j| PathSample {
                x: self.x_m[j],
                y: self.y_m[j],
                psi: self.heading_rad[j],
                kappa: self.kappa_per_m[j],
            })
            .collect();
        Path::from_samples(self.lap_m, &samples)
            .map_err(|e| ReferenceFileError::Path(e, file.to_owned()))
    }

    /// The MPC's reference, planning `margin_m` \[m\] inside the track edges.
    pub fn reference(&self, file: &str, margin_m: f64) -> Result<Reference, ReferenceFileError> {
        Reference::new(
            self.lap_m,
            self.kappa_per_m.clone(),
            self.x_ref.clone(),
            self.u_ref.clone(),
            self.edge_right_m.iter().map(|e| e + margin_m).collect(),
            self.edge_left_m.iter().map(|e| e - margin_m).collect(),
        )
        .map_err(|e| ReferenceFileError::Samples(e, file.to_owned()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring(n: usize) -> Reference {
        let lap = 100.0;
        let kappa = (0..n).map(|j| j as f64).collect();
        Reference::new(
            lap,
            kappa,
            vec![[1.0; NX]; n],
            vec![[2.0; NU]; n],
            vec![-3.0; n],
            vec![4.0; n],
        )
        .unwrap()
    }

    #[test]
    fn interpolates_and_wraps() {
        let r = ring(10);
        assert!((r.kappa(15.0) - 1.5).abs() < 1e-12);
        assert!((r.kappa(115.0) - 1.5).abs() < 1e-12);
        assert!((r.kappa(-85.0) - 1.5).abs() < 1e-12);
        // Between the last sample (9 at s = 90) and the first (0 at s = 100 ≡ 0).
        assert!((r.kappa(95.0) - 4.5).abs() < 1e-12);
        let p = r.at(42.0);
        assert_eq!((p.e_min, p.e_max, p.u[1]), (-3.0, 4.0, 2.0));
    }

    #[test]
    fn bad_samples_are_refused() {
        let n = 8;
        let mk = |lap: f64, lo: f64| {
            Reference::new(
                lap,
                vec![0.0; n],
                vec![[0.0; NX]; n],
                vec![[0.0; NU]; n],
                vec![lo; n],
                vec![1.0; n],
            )
        };
        assert_eq!(mk(0.0, -1.0), Err(ReferenceError::Length));
        assert_eq!(mk(10.0, 2.0), Err(ReferenceError::Bounds));
        assert_eq!(mk(10.0, f64::NAN), Err(ReferenceError::NonFinite));
    }
}
