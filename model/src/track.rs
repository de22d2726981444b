//! Closed planar paths parameterized by arc length, and the oval track (DESIGN.md §2).
//!
//! A [`Path`] stores dense samples `(x, y, ψ, κ)` on a uniform arc-length grid
//! `s_i = i Δs`, `Δs = L / n`. Between two samples the curvature is linear in `s` and the
//! path is the clothoid of that curvature, integrated from the left sample by 5-point
//! Gauss–Legendre quadrature (exact to rounding for the short intervals used here). A small
//! per-interval correction, linear in `s`, makes position and heading land exactly on the
//! right sample as well; it is zero to rounding when the samples come from a curve whose
//! curvature is itself linear across the interval, and ≈ 1e-5 rad / 1e-6 m across the few
//! intervals of the oval that contain a kink of `κ(s)` (a straight meeting a clothoid). So
//! position and heading are continuous everywhere, and exact at the samples.
//!
//! Conventions: `s` \[m\] wraps modulo the length `L` everywhere (negative too); `n` \[m\] is the
//! lateral offset, positive to the left of the direction of travel; the heading `ψ` \[rad\] is
//! measured counter-clockwise from the x axis; `κ` [1/m] is positive in left turns.

use std::f64::consts::{PI, TAU};

/// Sample spacing \[m\] requested for the oval's centerline; the actual spacing is `L / n`
/// with `n = ⌈L / 0.25⌉`, here 2406 samples of ≈ 0.24993 m. Dense enough that the
/// interpolation is exact to ≈ 1e-6 m even across a kink of `κ(s)` (module docs), and that the
/// global projection's Newton iteration starts within an eighth of a metre of its answer.
pub const DEFAULT_SAMPLE_DS_M: f64 = 0.25;

/// Half-width of the oval \[m\]: the centre of gravity is off track beyond `|n| > 6 m`.
pub const OVAL_HALF_WIDTH_M: f64 = 6.0;
/// Radius of the oval's arcs \[m\].
pub const OVAL_ARC_RADIUS_M: f64 = 40.0;
/// Length of each straight \[m\].
pub const OVAL_STRAIGHT_M: f64 = 150.0;
/// Length of each clothoid transition \[m\].
pub const OVAL_CLOTHOID_M: f64 = 25.0;
/// Angle of each arc \[rad\]: the two clothoids of a turn add `2 · 25/(2·40) = 0.625` rad, so the
/// turn is π.
pub const OVAL_ARC_ANGLE_RAD: f64 = PI - 0.625;
/// Lap length \[m\]: `2·150 + 4·25 + 2·40·(π − 0.625) = 350 + 80π ≈ 601.3274`.
pub const OVAL_LAP_M: f64 = 350.0 + 80.0 * PI;

/// Gauss–Legendre nodes on [-1, 1] (5 points, exact for polynomials of degree 9).
const GL_X: [f64; 5] = [
    -0.906_179_845_938_664,
    -0.538_469_310_105_683,
    0.0,
    0.538_469_310_105_683,
    0.906_179_845_938_664,
];
/// Gauss–Legendre weights matching [`GL_X`].
const GL_W: [f64; 5] = [
    0.236_926_885_056_189_1,
    0.478_628_670_499_366_5,
    0.568_888_888_888_888_9,
    0.478_628_670_499_366_5,
    0.236_926_885_056_189_1,
];

/// `a` wrapped into `[−π, π]` \[rad\].
pub fn wrap_to_pi(a: f64) -> f64 {
    a - TAU * (a / TAU).round()
}

/// A planar pose: position \[m\] and heading `psi` \[rad\].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub psi: f64,
}

/// A point expressed relative to a path: arc length `s ∈ [0, L)` \[m\] of the foot point and
/// lateral offset `n` \[m\], positive to the left.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    pub s: f64,
    pub n: f64,
}

/// One sample of a path: position \[m\], heading `psi` \[rad\] and curvature `kappa` [1/m].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PathSample {
    pub x: f64,
    pub y: f64,
    pub psi: f64,
    pub kappa: f64,
}

/// A piece of a centerline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Segment {
    /// Zero curvature over `length` \[m\].
    Straight { length: f64 },
    /// Curvature linear in `s` from `kappa_start` to `kappa_end` [1/m] over `length` \[m\].
    Clothoid {
        length: f64,
        kappa_start: f64,
        kappa_end: f64,
    },
    /// Constant curvature `kappa` [1/m] over `length` \[m\].
    Arc { length: f64, kappa: f64 },
}

impl Segment {
    /// Length of the segment \[m\].
    pub fn length(&self) -> f64 {
        match *self {
            Segment::Straight { length }
            | Segment::Clothoid { length, .. }
            | Segment::Arc { length, .. } => length,
        }
    }

    /// Curvature at the start and at the end [1/m].
    pub fn kappa_ends(&self) -> (f64, f64) {
        match *self {
            Segment::Straight { .. } => (0.0, 0.0),
            Segment::Clothoid {
                kappa_start,
                kappa_end,
                ..
            } => (kappa_start, kappa_end),
            Segment::Arc { kappa, .. } => (kappa, kappa),
        }
    }

    /// Pose after `t ∈ [0, length]` \[m\] along the segment from `start`.
    pub fn advance(&self, start: Pose, t: f64) -> Pose {
        let (k0, k1) = self.kappa_ends();
        let q = if self.length() > 0.0 {
            (k1 - k0) / self.length()
        } else {
            0.0
        };
        // Composite quadrature: panels short enough that GL5 is exact to rounding.
        let panels = ((t.abs() / DEFAULT_SAMPLE_DS_M).ceil() as usize).max(1);
        let h = t / panels as f64;
        let mut p = start;
        for j in 0..panels {
            let t0 = j as f64 * h;
            let psi0 = start.psi + k0 * t0 + 0.5 * q * t0 * t0;
            let k_at = k0 + q * t0;
            let (dx, dy) = clothoid_chord(psi0, k_at, q, h);
            p.x += dx;
            p.y += dy;
        }
        p.psi = start.psi + k0 * t + 0.5 * q * t * t;
        p
    }

    fn check(&self, index: usize) -> Result<(), PathError> {
        let (k0, k1) = self.kappa_ends();
        let len = self.length();
        if !(len.is_finite() && len > 0.0) {
            return Err(PathError::BadSegment {
                index,
                problem: "length must be finite and positive",
            });
        }
        if !(k0.is_finite() && k1.is_finite()) {
            return Err(PathError::BadSegment {
                index,
                problem: "curvature must be finite",
            });
        }
        Ok(())
    }
}

/// Displacement `∫₀ᵗ (cos ψ, sin ψ) dτ` [m] along the clothoid `ψ(τ) = psi0 + k0 τ + q τ²/2`.
fn clothoid_chord(psi0: f64, k0: f64, q: f64, t: f64) -> (f64, f64) {
    let half = 0.5 * t;
    let (mut cx, mut cy) = (0.0, 0.0);
    for (xi, w) in GL_X.iter().zip(GL_W) {
        let tau = half * (1.0 + xi);
        let (s, c) = (psi0 + k0 * tau + 0.5 * q * tau * tau).sin_cos();
        cx += w * c;
        cy += w * s;
    }
    (cx * half, cy * half)
}

/// End pose after the `segments` in order from `start` (exact up to quadrature rounding).
pub fn segments_end_pose(start: Pose, segments: &[Segment]) -> Pose {
    segments
        .iter()
        .fold(start, |p, seg| seg.advance(p, seg.length()))
}

/// Why a path could not be built.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PathError {
    /// The requested sample spacing is not a positive finite number.
    #[error("sample spacing must be finite and positive, got {0} m")]
    BadSampleSpacing(f64),
    /// A segment's length or curvature is not acceptable.
    #[error("segment {index}: {problem}")]
    BadSegment { index: usize, problem: &'static str },
    /// The segments do not end where they started (position gap \[m\], heading gap modulo 2π \[rad\]).
    #[error("the path does not close: end is {gap_m} m and {heading_gap_rad} rad from the start")]
    NotClosed { gap_m: f64, heading_gap_rad: f64 },
    /// Fewer samples or points than a closed curve needs.
    #[error("a closed path needs at least {min} samples or points, got {got}")]
    TooFew { got: usize, min: usize },
    /// A sample, point or the length is NaN or infinite.
    #[error("{what} {index} is not finite")]
    NonFinite { what: &'static str, index: usize },
    /// Consecutive samples are not one grid step `L / n` apart (within 1%).
    #[error(
        "samples {index} and the next are {chord_m} m apart, expected ≈ {ds_m} m (uniform arc-length grid)"
    )]
    NonUniform {
        index: usize,
        chord_m: f64,
        ds_m: f64,
    },
    /// Two consecutive points coincide, so the chord-length parameterization is undefined.
    #[error("points {index} and the next coincide")]
    RepeatedPoint { index: usize },
}

/// A closed planar curve parameterized by arc length `s ∈ [0, L)` (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Path {
    length: f64,
    ds: f64,
    inv_ds: f64,
    /// `n + 1` samples; the last repeats the first, with the heading advanced by the total turn.
    samples: Vec<PathSample>,
    /// Per interval: heading correction `ψ_{i+1} − ψ_i − Δs (κ_i + κ_{i+1})/2` [rad].
    heading_fix: Vec<f64>,
    /// Per interval: position correction `p_{i+1} − (p_i + clothoid chord)` [m].
    point_fix: Vec<(f64, f64)>,
}

/// Newton iterations of a projection before giving up.
const PROJECT_MAX_ITER: usize = 16;
/// Along-track residual [m] at which a projection is converged.
const PROJECT_TOL_M: f64 = 1e-10;
/// How far [m] the local search may move from the hint before the global search takes over.
const PROJECT_WINDOW_M: f64 = 10.0;
/// Largest `|n|` [m] the local search may return: a hint on a neighbouring branch of the path
/// (the other straight of the oval) also has a foot point, far to the side; the global search
/// settles such cases.
const PROJECT_LOCAL_MAX_N_M: f64 = 25.0;
/// Smallest `1 − κ n` accepted: beyond the centre of curvature the foot point is ambiguous.
const PROJECT_MIN_METRIC: f64 = 0.05;

impl Path {
    /// Sample the curve made of `segments` from `start`, with spacing close to `sample_ds`
    /// \[m\] (exactly `L / ⌈L / sample_ds⌉`). The segments must close the loop: position within
    /// 1e-6 m and heading within 1e-9 rad of a multiple of 2π.
    pub fn from_segments(
        start: Pose,
        segments: &[Segment],
        sample_ds: f64,
    ) -> Result<Self, PathError> {
        if !(sample_ds.is_finite() && sample_ds > 0.0) {
            return Err(PathError::BadSampleSpacing(sample_ds));
        }
        if segments.is_empty() {
            return Err(PathError::TooFew { got: 0, min: 1 });
        }
        for (i, seg) in segments.iter().enumerate() {
            seg.check(i)?;
        }
        let end = segments_end_pose(start, segments);
        let turn = end.psi - start.psi;
        let heading_gap = wrap_to_pi(turn);
        let gap = (end.x - start.x).hypot(end.y - start.y);
        if gap > 1e-6 || heading_gap.abs() > 1e-9 {
            return Err(PathError::NotClosed {
                gap_m: gap,
                heading_gap_rad: heading_gap,
            });
        }
        let length: f64 = segments.iter().map(Segment::length).sum();
        let n = ((length / sample_ds).ceil() as usize).max(3);
        let ds = length / n as f64;

        // March through the segments sample by sample.
        let mut samples = Vec::with_capacity(n + 1);
        let (k0, _) = segments[0].kappa_ends();
        samples.push(PathSample {
            x: start.x,
            y: start.y,
            psi: start.psi,
            kappa: k0,
        });
        let mut seg = 0;
        let mut seg_start_s = 0.0;
        let mut seg_start_pose = start;
        // Offset of the previous sample in the current segment, if it lies in it.
        let mut prev_t: Option<f64> = Some(0.0);
        for i in 1..n {
            let s_i = i as f64 * ds;
            while seg + 1 < segments.len() && s_i >= seg_start_s + segments[seg].length() {
                seg_start_pose = segments[seg].advance(seg_start_pose, segments[seg].length());
                seg_start_s += segments[seg].length();
                seg += 1;
                prev_t = None;
            }
            let sg = &segments[seg];
            let t = s_i - seg_start_s;
            let (ka, kb) = sg.kappa_ends();
            let q = (kb - ka) / sg.length();
            // Heading from the segment start (exact); position from the previous sample in the
            // segment, or from the segment start for the first sample after a segment end.
            let psi = seg_start_pose.psi + ka * t + 0.5 * q * t * t;
            let (x, y) = match prev_t {
                Some(t0) => {
                    let prev = samples[samples.len() - 1];
                    let (dx, dy) = clothoid_chord(prev.psi, ka + q * t0, q, t - t0);
                    (prev.x + dx, prev.y + dy)
                }
                None => {
                    let p = sg.advance(seg_start_pose, t);
                    (p.x, p.y)
                }
            };
            prev_t = Some(t);
            samples.push(PathSample {
                x,
                y,
                psi,
                kappa: ka + q * t,
            });
        }
        let closing_turn = TAU * (turn / TAU).round();
        Ok(Self::from_closed_samples(length, samples, closing_turn))
    }

    /// A path from `samples` at `s_i = i L / n`, `i = 0 … n−1`, of a closed curve of length
    /// `length` \[m\]; sample `n` is sample 0 again. Headings may be wrapped or unwrapped (they
    /// are unwrapped here, assuming less than π of turn between samples). Consecutive samples
    /// must be one grid step apart within 1% (a check that the grid is in arc length).
    pub fn from_samples(length: f64, samples: &[PathSample]) -> Result<Self, PathError> {
        let n = samples.len();
        if n < 3 {
            return Err(PathError::TooFew { got: n, min: 3 });
        }
        if !(length.is_finite() && length > 0.0) {
            return Err(PathError::NonFinite {
                what: "length",
                index: 0,
            });
        }
        for (i, p) in samples.iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite() && p.psi.is_finite() && p.kappa.is_finite()) {
                return Err(PathError::NonFinite {
                    what: "sample",
                    index: i,
                });
            }
        }
        let ds = length / n as f64;
        for i in 0..n {
            let (a, b) = (samples[i], samples[(i + 1) % n]);
            let chord = (b.x - a.x).hypot(b.y - a.y);
            if (chord - ds).abs() > 0.01 * ds {
                return Err(PathError::NonUniform {
                    index: i,
                    chord_m: chord,
                    ds_m: ds,
                });
            }
        }
        let mut unwrapped: Vec<PathSample> = Vec::with_capacity(n + 1);
        unwrapped.push(samples[0]);
        for p in &samples[1..] {
            let prev = unwrapped.last().map_or(0.0, |q| q.psi);
            unwrapped.push(PathSample {
                psi: prev + wrap_to_pi(p.psi - prev),
                ..*p
            });
        }
        let last = unwrapped[n - 1].psi;
        let end_psi = last + wrap_to_pi(samples[0].psi - last);
        let turn = end_psi - samples[0].psi;
        Ok(Self::from_closed_samples(length, unwrapped, turn))
    }

    /// A path through `points` of a closed curve (the last point joins the first; a repeated
    /// first point at the end is dropped): a periodic cubic spline in chord length, resampled
    /// in its own arc length with spacing close to `sample_ds` \[m\], heading and curvature taken
    /// from the spline (`κ = (x'y'' − y'x'')/|r'|³`). The loop closes exactly by construction.
    pub fn from_points_periodic(points: &[(f64, f64)], sample_ds: f64) -> Result<Self, PathError> {
        if !(sample_ds.is_finite() && sample_ds > 0.0) {
            return Err(PathError::BadSampleSpacing(sample_ds));
        }
        let mut pts = points;
        if pts.len() > 1 && pts.first() == pts.last() {
            pts = &pts[..pts.len() - 1];
        }
        if pts.len() < 3 {
            return Err(PathError::TooFew {
                got: pts.len(),
                min: 3,
            });
        }
        for (i, p) in pts.iter().enumerate() {
            if !(p.0.is_finite() && p.1.is_finite()) {
                return Err(PathError::NonFinite {
                    what: "point",
                    index: i,
                });
            }
        }
        let spline = PeriodicSpline::through(pts)?;
        let length = spline.length();
        let n = ((length / sample_ds).ceil() as usize).max(3);
        let ds = length / n as f64;
        let mut samples = Vec::with_capacity(n + 1);
        let mut piece = 0;
        let mut prev_psi = 0.0;
        for j in 0..n {
            let s = j as f64 * ds;
            while piece + 1 < spline.pieces() && s >= spline.arc_start[piece + 1] {
                piece += 1;
            }
            let t = spline.param_at_arc(piece, s - spline.arc_start[piece]);
            let ((x, y), (dx, dy), (ddx, ddy)) = spline.eval(piece, t);
            let speed = dx.hypot(dy);
            let psi_wrapped = dy.atan2(dx);
            let psi = if j == 0 {
                psi_wrapped
            } else {
                prev_psi + wrap_to_pi(psi_wrapped - prev_psi)
            };
            prev_psi = psi;
            samples.push(PathSample {
                x,
                y,
                psi,
                kappa: (dx * ddy - dy * ddx) / (speed * speed * speed),
            });
        }
        let end_psi = prev_psi + wrap_to_pi(samples[0].psi - prev_psi);
        let turn = end_psi - samples[0].psi;
        Ok(Self::from_closed_samples(length, samples, turn))
    }

    /// Finish a path from `n` samples with unwrapped headings and the total turn over the lap.
    fn from_closed_samples(length: f64, mut samples: Vec<PathSample>, turn: f64) -> Self {
        let n = samples.len();
        let ds = length / n as f64;
        let first = samples[0];
        samples.push(PathSample {
            psi: first.psi + turn,
            ..first
        });
        let mut heading_fix = Vec::with_capacity(n);
        let mut point_fix = Vec::with_capacity(n);
        for i in 0..n {
            let (a, b) = (samples[i], samples[i + 1]);
            let eps = b.psi - a.psi - 0.5 * ds * (a.kappa + b.kappa);
            let q = (b.kappa - a.kappa) / ds;
            // Corrected heading: ψ_a + κ_a t + q t²/2 + ε t/Δs, i.e. κ_a + ε/Δs at t = 0.
            let (cx, cy) = clothoid_chord(a.psi, a.kappa + eps / ds, q, ds);
            heading_fix.push(eps);
            point_fix.push((b.x - a.x - cx, b.y - a.y - cy));
        }
        Self {
            length,
            ds,
            inv_ds: 1.0 / ds,
            samples,
            heading_fix,
            point_fix,
        }
    }

    /// Length `L` of the closed path \[m\].
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Spacing `Δs = L / n` of the stored samples \[m\].
    pub fn sample_ds(&self) -> f64 {
        self.ds
    }

    /// Number `n` of stored samples (the sample at `s = L` is sample 0 again).
    pub fn num_samples(&self) -> usize {
        self.samples.len() - 1
    }

    /// Sample `i ∈ [0, n)` at `s = i Δs`, heading on the lap's unwrapped branch.
    pub fn sample(&self, i: usize) -> PathSample {
        self.samples[i]
    }

    /// Heading gained over one lap \[rad\]: `2π` for a counter-clockwise loop, `−2π` clockwise.
    pub fn total_turn(&self) -> f64 {
        self.samples[self.samples.len() - 1].psi - self.samples[0].psi
    }

    /// `s` wrapped into `[0, L)` \[m\].
    pub fn wrap(&self, s: f64) -> f64 {
        let w = s.rem_euclid(self.length);
        // rem_euclid of a tiny negative number rounds to L itself.
        if w >= self.length { 0.0 } else { w }
    }

    /// Signed shortest difference `a − b` along the loop, in `[−L/2, L/2)` \[m\].
    pub fn s_diff(&self, a: f64, b: f64) -> f64 {
        let half = 0.5 * self.length;
        (a - b + half).rem_euclid(self.length) - half
    }

    /// Interval index and offset `t ∈ [0, Δs]` [m] of the wrapped `s`.
    #[inline]
    fn locate(&self, s: f64) -> (usize, f64) {
        let s = self.wrap(s);
        let i = ((s * self.inv_ds) as usize).min(self.num_samples() - 1);
        (i, s - i as f64 * self.ds)
    }

    /// Curvature `κ(s)` [1/m], linear between samples; positive in left turns.
    pub fn kappa(&self, s: f64) -> f64 {
        let (i, t) = self.locate(s);
        let (a, b) = (self.samples[i], self.samples[i + 1]);
        a.kappa + (b.kappa - a.kappa) * (t * self.inv_ds)
    }

    /// Heading `ψ(s)` \[rad\] of the tangent, counter-clockwise from the x axis.
    ///
    /// Continuous and unwrapped along one lap: `ψ(0)` is the start heading and
    /// `ψ(s) → ψ(0) + total_turn()` as `s → L`. `s` is wrapped first, so at the lap wrap the
    /// value jumps back by the total turn (2π on the oval); compare headings modulo 2π
    /// ([`wrap_to_pi`]).
    pub fn heading(&self, s: f64) -> f64 {
        let (i, t) = self.locate(s);
        self.heading_in(i, t)
    }

    #[inline]
    fn heading_in(&self, i: usize, t: f64) -> f64 {
        let (a, b) = (self.samples[i], self.samples[i + 1]);
        let q = (b.kappa - a.kappa) * self.inv_ds;
        a.psi + (a.kappa + self.heading_fix[i] * self.inv_ds) * t + 0.5 * q * t * t
    }

    /// Position `(x, y)` \[m\] of the path at `s`.
    pub fn point(&self, s: f64) -> (f64, f64) {
        let (i, t) = self.locate(s);
        self.point_in(i, t)
    }

    #[inline]
    fn point_in(&self, i: usize, t: f64) -> (f64, f64) {
        let (a, b) = (self.samples[i], self.samples[i + 1]);
        let q = (b.kappa - a.kappa) * self.inv_ds;
        let (cx, cy) = clothoid_chord(a.psi, a.kappa + self.heading_fix[i] * self.inv_ds, q, t);
        let w = t * self.inv_ds;
        let (fx, fy) = self.point_fix[i];
        (a.x + cx + w * fx, a.y + cy + w * fy)
    }

    /// The pose at offset `n` \[m\] (positive left) from the path at `s`; `psi` is the path
    /// heading \[rad\] (as [`Path::heading`]).
    pub fn pose(&self, s: f64, n: f64) -> Pose {
        let (i, t) = self.locate(s);
        let (x, y) = self.point_in(i, t);
        let psi = self.heading_in(i, t);
        let (sp, cp) = psi.sin_cos();
        Pose {
            x: x - n * sp,
            y: y + n * cp,
            psi,
        }
    }

    /// Foot point `s` \[m\] and signed offset `n` \[m\] of the point `(x, y)` \[m\]: the `s` at which
    /// the path's normal passes through the point.
    ///
    /// With a `hint_s` \[m\] (e.g. the previous answer), Newton's method runs from the hint and
    /// is accepted if it converges within 10 m of it and within 25 m of the path; otherwise, or
    /// without a hint, the nearest sample over the whole lap seeds the same iteration. Local
    /// search is O(1), the global search O(n) (a few µs on the oval); neither allocates. Newton
    /// uses the exact derivative `d/ds[(P − c(s))·t(s)] = −(1 − κ n)`, so the answer is
    /// converged to ≈ 1e-10 m, and `project(pose(s, n))` returns `(s, n)`. Points beyond the
    /// centre of curvature (`1 − κ n ≤ 0.05`) have no well-defined foot there and get the
    /// nearest sample's `s` if no other foot is found.
    pub fn project(&self, x: f64, y: f64, hint_s: Option<f64>) -> Projection {
        if let Some(hint) = hint_s.filter(|h| h.is_finite())
            && let Some(p) = self.newton(x, y, hint, Some(PROJECT_WINDOW_M))
            && p.n.abs() <= PROJECT_LOCAL_MAX_N_M
        {
            return p;
        }
        let mut best = (0, f64::INFINITY);
        for (i, p) in self.samples[..self.num_samples()].iter().enumerate() {
            let d2 = (p.x - x).powi(2) + (p.y - y).powi(2);
            if d2 < best.1 {
                best = (i, d2);
            }
        }
        let s0 = best.0 as f64 * self.ds;
        self.newton(x, y, s0, None).unwrap_or_else(|| {
            let p = self.samples[best.0];
            let (sp, cp) = p.psi.sin_cos();
            Projection {
                s: s0,
                n: -(x - p.x) * sp + (y - p.y) * cp,
            }
        })
    }

    /// Newton iteration for the foot point from `s0`; `None` if it fails or leaves the window.
    fn newton(&self, x: f64, y: f64, s0: f64, window: Option<f64>) -> Option<Projection> {
        let mut s = s0;
        for _ in 0..PROJECT_MAX_ITER {
            let (i, t) = self.locate(s);
            let (px, py) = self.point_in(i, t);
            let psi = self.heading_in(i, t);
            let kappa = self.samples[i].kappa
                + (self.samples[i + 1].kappa - self.samples[i].kappa) * (t * self.inv_ds);
            let (sp, cp) = psi.sin_cos();
            let (dx, dy) = (x - px, y - py);
            let along = dx * cp + dy * sp;
            let n = -dx * sp + dy * cp;
            let metric = 1.0 - kappa * n;
            if metric < PROJECT_MIN_METRIC {
                return None;
            }
            if along.abs() < PROJECT_TOL_M {
                return Some(Projection { s: self.wrap(s), n });
            }
            s += along / metric;
            if window.is_some_and(|w| (s - s0).abs() > w) {
                return None;
            }
        }
        None
    }

    /// Curvilinear coordinates of a moving point: `(s, n, Δφ)` with `s` \[m\] and `n` \[m\] as in
    /// [`Path::project`], and `Δφ = wrap_to_pi(course − ψ(s))` \[rad\], where `course` \[rad\] is
    /// the direction of the velocity vector (`ψ_body + β` for a car).
    pub fn frenet(&self, x: f64, y: f64, course: f64, hint_s: Option<f64>) -> (f64, f64, f64) {
        let p = self.project(x, y, hint_s);
        (p.s, p.n, wrap_to_pi(course - self.heading(p.s)))
    }
}

/// Periodic cubic spline through points, in cumulative chord length `u`.
struct PeriodicSpline {
    /// Knots: points `p_0 … p_{m−1}` and `p_m = p_0`.
    px: Vec<f64>,
    py: Vec<f64>,
    /// Piece lengths in the parameter `u` (chords) [m].
    h: Vec<f64>,
    /// Second derivatives at the knots, periodic.
    mx: Vec<f64>,
    my: Vec<f64>,
    /// Arc length at the start of each piece, and the total at the end [m].
    arc_start: Vec<f64>,
}

impl PeriodicSpline {
    fn through(pts: &[(f64, f64)]) -> Result<Self, PathError> {
        let m = pts.len();
        let mut px: Vec<f64> = pts.iter().map(|p| p.0).collect();
        let mut py: Vec<f64> = pts.iter().map(|p| p.1).collect();
        px.push(pts[0].0);
        py.push(pts[0].1);
        let mut h = Vec::with_capacity(m);
        for i in 0..m {
            let c = (px[i + 1] - px[i]).hypot(py[i + 1] - py[i]);
            if c <= 0.0 {
                return Err(PathError::RepeatedPoint { index: i });
            }
            h.push(c);
        }
        let mx = periodic_second_derivatives(&px, &h);
        let my = periodic_second_derivatives(&py, &h);
        let mut sp = Self {
            px,
            py,
            h,
            mx,
            my,
            arc_start: Vec::with_capacity(m + 1),
        };
        let mut acc = 0.0;
        sp.arc_start.push(0.0);
        for i in 0..m {
            acc += sp.arc_in_piece(i, sp.h[i]);
            sp.arc_start.push(acc);
        }
        Ok(sp)
    }

    fn pieces(&self) -> usize {
        self.h.len()
    }

    fn length(&self) -> f64 {
        self.arc_start[self.pieces()]
    }

    /// Value, first and second derivative in `u` of piece `i` at `t ∈ [0, h_i]`.
    fn eval(&self, i: usize, t: f64) -> ((f64, f64), (f64, f64), (f64, f64)) {
        let h = self.h[i];
        let one = |p: &[f64], mm: &[f64]| {
            let (m0, m1) = (mm[i], mm[(i + 1) % mm.len()]);
            let b = (p[i + 1] - p[i]) / h - h * (2.0 * m0 + m1) / 6.0;
            let d = (m1 - m0) / h;
            (
                p[i] + b * t + 0.5 * m0 * t * t + d * t * t * t / 6.0,
                b + m0 * t + 0.5 * d * t * t,
                m0 + d * t,
            )
        };
        let (x, dx, ddx) = one(&self.px, &self.mx);
        let (y, dy, ddy) = one(&self.py, &self.my);
        ((x, y), (dx, dy), (ddx, ddy))
    }

    fn speed(&self, i: usize, t: f64) -> f64 {
        let (_, (dx, dy), _) = self.eval(i, t);
        dx.hypot(dy)
    }

    /// Arc length of piece `i` from `u = 0` to `t` [m] (composite GL5, 4 panels).
    fn arc_in_piece(&self, i: usize, t: f64) -> f64 {
        let panels = 4;
        let w = t / panels as f64;
        let mut acc = 0.0;
        for j in 0..panels {
            let a = j as f64 * w;
            for (xi, gw) in GL_X.iter().zip(GL_W) {
                acc += gw * self.speed(i, a + 0.5 * w * (1.0 + xi));
            }
        }
        0.5 * w * acc
    }

    /// Parameter `t` on piece `i` at which the arc length from the piece start is `arc` [m].
    fn param_at_arc(&self, i: usize, arc: f64) -> f64 {
        let piece_arc = self.arc_start[i + 1] - self.arc_start[i];
        let mut t = (arc / piece_arc * self.h[i]).clamp(0.0, self.h[i]);
        for _ in 0..20 {
            let f = self.arc_in_piece(i, t) - arc;
            if f.abs() < 1e-13 * (1.0 + piece_arc) {
                break;
            }
            t = (t - f / self.speed(i, t)).clamp(0.0, self.h[i]);
        }
        t
    }
}

/// Second derivatives of the periodic cubic spline through values `p` (length `m + 1`,
/// `p_m = p_0`) with piece lengths `h` (length `m`): the cyclic tridiagonal system
/// `h_{i−1} M_{i−1} + 2(h_{i−1} + h_i) M_i + h_i M_{i+1} = 6(Δ_i − Δ_{i−1})`,
/// `Δ_i = (p_{i+1} − p_i)/h_i`, solved by the Sherman–Morrison form of the Thomas algorithm.
fn periodic_second_derivatives(p: &[f64], h: &[f64]) -> Vec<f64> {
    let m = h.len();
    let slope = |i: usize| (p[i + 1] - p[i]) / h[i];
    let prev = |i: usize| (i + m - 1) % m;
    let a: Vec<f64> = (0..m).map(|i| h[prev(i)]).collect();
    let b: Vec<f64> = (0..m).map(|i| 2.0 * (h[prev(i)] + h[i])).collect();
    let c: Vec<f64> = h.to_vec();
    let d: Vec<f64> = (0..m).map(|i| 6.0 * (slope(i) - slope(prev(i)))).collect();
    // Corner terms: row 0 has a[0] at column m−1, row m−1 has c[m−1] at column 0.
    let (alpha, beta) = (c[m - 1], a[0]);
    let gamma = -b[0];
    let mut bb = b.clone();
    bb[0] -= gamma;
    bb[m - 1] -= alpha * beta / gamma;
    let x = thomas(&a, &bb, &c, &d);
    let mut u = vec![0.0; m];
    u[0] = gamma;
    u[m - 1] = alpha;
    let z = thomas(&a, &bb, &c, &u);
    let fact = (x[0] + beta * x[m - 1] / gamma) / (1.0 + z[0] + beta * z[m - 1] / gamma);
    x.iter().zip(&z).map(|(xi, zi)| xi - fact * zi).collect()
}

/// Solve the tridiagonal system with sub-diagonal `a` (a[0] unused), diagonal `b` and
/// super-diagonal `c` (c[m−1] unused).
fn thomas(a: &[f64], b: &[f64], c: &[f64], d: &[f64]) -> Vec<f64> {
    let m = b.len();
    let mut cp = vec![0.0; m];
    let mut dp = vec![0.0; m];
    cp[0] = c[0] / b[0];
    dp[0] = d[0] / b[0];
    for i in 1..m {
        let den = b[i] - a[i] * cp[i - 1];
        cp[i] = c[i] / den;
        dp[i] = (d[i] - a[i] * dp[i - 1]) / den;
    }
    let mut x = vec![0.0; m];
    x[m - 1] = dp[m - 1];
    for i in (0..m - 1).rev() {
        x[i] = dp[i] - cp[i] * x[i + 1];
    }
    x
}

/// A track: a closed centerline and a constant half-width.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// The centerline; friction patches and the off-track test refer to its `s` and `n`.
    pub centerline: Path,
    /// Lateral distance \[m\] from the centerline beyond which the centre of gravity is off track.
    pub half_width_m: f64,
}

impl Track {
    /// The oval of DESIGN.md §2: counter-clockwise, `s = 0` at the start of the first straight,
    /// at (0, 0) heading east (+x); straight 150 m → clothoid 25 m (κ 0 → 1/40) → arc R = 40 m
    /// of π − 0.625 rad → clothoid 25 m (1/40 → 0), twice. Lap [`OVAL_LAP_M`] ≈ 601.327 m,
    /// half-width 6 m, samples every ≈ 0.25 m.
    pub fn oval() -> Self {
        let centerline =
            Path::from_segments(Pose::default(), &oval_segments(), DEFAULT_SAMPLE_DS_M)
                .expect("the oval closes (tested)");
        Self {
            centerline,
            half_width_m: OVAL_HALF_WIDTH_M,
        }
    }

    /// Lap length of the centerline \[m\].
    pub fn lap_length(&self) -> f64 {
        self.centerline.length()
    }

    /// Whether a lateral offset `n` \[m\] from the centerline is off track: `|n| > half-width`.
    pub fn is_off_track(&self, n: f64) -> bool {
        n.abs() > self.half_width_m
    }
}

/// The oval's centerline segments, from `s = 0`.
pub fn oval_segments() -> [Segment; 8] {
    let k = 1.0 / OVAL_ARC_RADIUS_M;
    let turn = [
        Segment::Clothoid {
            length: OVAL_CLOTHOID_M,
            kappa_start: 0.0,
            kappa_end: k,
        },
        Segment::Arc {
            length: OVAL_ARC_RADIUS_M * OVAL_ARC_ANGLE_RAD,
            kappa: k,
        },
        Segment::Clothoid {
            length: OVAL_CLOTHOID_M,
            kappa_start: k,
            kappa_end: 0.0,
        },
    ];
    let straight = Segment::Straight {
        length: OVAL_STRAIGHT_M,
    };
    [
        straight, turn[0], turn[1], turn[2], straight, turn[0], turn[1], turn[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    #[test]
    fn oval_segments_close_the_loop() {
        let end = segments_end_pose(Pose::default(), &oval_segments());
        assert!(end.x.abs() < 1e-9 && end.y.abs() < 1e-9, "end at {end:?}");
        assert!((end.psi - TAU).abs() < 1e-12, "heading gained {}", end.psi);
        // The first turn ends heading west, 2 (R + clothoid offset) north of the start line.
        let half = segments_end_pose(Pose::default(), &oval_segments()[..4]);
        assert!((half.psi - PI).abs() < 1e-12 && (half.x - OVAL_STRAIGHT_M).abs() < 1e-9);
    }

    #[test]
    fn oval_lap_length_is_exact() {
        let track = Track::oval();
        let sum: f64 = oval_segments().iter().map(Segment::length).sum();
        assert!((sum - OVAL_LAP_M).abs() < 1e-12);
        assert!(
            (track.lap_length() - 601.327_412_287).abs() < 1e-8,
            "{}",
            track.lap_length()
        );
        assert_eq!(track.centerline.num_samples(), 2406);
        assert!((track.centerline.total_turn() - TAU).abs() < 1e-12);
    }

    #[test]
    fn oval_path_closes_and_is_continuous_at_the_wrap() {
        let c = Track::oval().centerline;
        let l = c.length();
        let (x0, y0) = c.point(0.0);
        let (xe, ye) = c.point(l - 1e-9);
        assert!((x0.hypot(y0)) < 1e-12);
        assert!(
            (xe - x0).hypot(ye - y0) < 1e-8,
            "gap {}",
            (xe - x0).hypot(ye - y0)
        );
        assert!((c.heading(l - 1e-9) - TAU).abs() < 1e-9);
        assert_eq!(c.heading(l), c.heading(0.0));
        assert_eq!(c.point(-1.0), c.point(l - 1.0));
        assert_eq!(c.point(l + 3.0), c.point(3.0));
    }

    #[test]
    fn oval_samples_match_the_segments_exactly() {
        let c = Track::oval().centerline;
        let segs = oval_segments();
        // Anywhere, including inside intervals that hold a curvature kink.
        let mut s0 = 0.0;
        let mut start = Pose::default();
        for seg in &segs {
            for f in [0.0, 0.013, 0.31, 0.5, 0.77, 0.999] {
                let t = f * seg.length();
                let exact = seg.advance(start, t);
                let (x, y) = c.point(s0 + t);
                assert!((x - exact.x).hypot(y - exact.y) < 1e-6, "at s = {}", s0 + t);
                let dpsi = wrap_to_pi(c.heading(s0 + t) - exact.psi);
                assert!(dpsi.abs() < 1e-4, "heading at s = {}: {dpsi}", s0 + t);
            }
            start = seg.advance(start, seg.length());
            s0 += seg.length();
        }
    }

    #[test]
    fn oval_curvature_is_continuous_and_has_the_right_pieces() {
        let c = Track::oval().centerline;
        let max_jump = (0..c.num_samples())
            .map(|i| (c.sample((i + 1) % c.num_samples()).kappa - c.sample(i).kappa).abs())
            .fold(0.0, f64::max);
        // One sample step of the clothoid's curvature rate (1/40 over 25 m).
        assert!(
            max_jump <= 0.025 / 25.0 * c.sample_ds() + 1e-12,
            "{max_jump}"
        );
        assert_eq!(c.kappa(75.0), 0.0);
        assert!((c.kappa(150.0 + 12.5) - 0.0125).abs() < 1e-9);
        assert!((c.kappa(225.0) - 0.025).abs() < 1e-15);
        assert!((c.kappa(OVAL_LAP_M - 12.5) - 0.0125).abs() < 1e-9);
        // Point and heading are continuous across every sample boundary.
        for i in 0..c.num_samples() {
            let s = i as f64 * c.sample_ds();
            let (a, b) = (c.point(s - 1e-9), c.point(s + 1e-9));
            assert!(
                (a.0 - b.0).hypot(a.1 - b.1) < 1e-8,
                "point jump at sample {i}"
            );
            if i > 0 {
                assert!((c.heading(s - 1e-9) - c.heading(s + 1e-9)).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn heading_is_the_direction_of_the_path() {
        let c = Track::oval().centerline;
        let h = 1e-4;
        for s in [10.0, 160.0, 200.0, 287.0, 400.0, 590.0, 601.0] {
            let (a, b) = (c.point(s - h), c.point(s + h));
            let dir = (b.1 - a.1).atan2(b.0 - a.0);
            assert!(wrap_to_pi(dir - c.heading(s)).abs() < 1e-6, "s = {s}");
        }
    }

    fn assert_round_trips(c: &Path, rng: &mut StdRng, n_max: f64, cases: usize) {
        let l = c.length();
        for k in 0..cases {
            let s = match k % 4 {
                0 => rng.random_range(0.0..l),
                1 => l - rng.random_range(0.0..1.0),
                2 => rng.random_range(0.0..1.0),
                _ => (k % 7) as f64 * c.sample_ds() + rng.random_range(-1e-9..1e-9),
            };
            let s = c.wrap(s);
            let n = rng.random_range(-n_max..n_max);
            let p = c.pose(s, n);
            let hints = [
                None,
                Some(s),
                Some(s + rng.random_range(-3.0..3.0)),
                Some(s + 0.5 * l),
                Some(s - l),
                Some(f64::NAN),
            ];
            for hint in hints {
                let q = c.project(p.x, p.y, hint);
                let ds = c.s_diff(q.s, s);
                assert!(
                    ds.abs() < 1e-8 && (q.n - n).abs() < 1e-8,
                    "s = {s}, n = {n}, hint {hint:?}: got {q:?} (ds {ds:e})"
                );
                assert!((0.0..l).contains(&q.s));
            }
        }
    }

    #[test]
    fn projection_round_trips_on_the_oval() {
        let c = Track::oval().centerline;
        let mut rng = StdRng::seed_from_u64(7);
        assert_round_trips(&c, &mut rng, OVAL_HALF_WIDTH_M, 2000);
    }

    #[test]
    fn frenet_reports_the_course_relative_to_the_path() {
        let c = Track::oval().centerline;
        let p = c.pose(600.5, 2.0);
        let (s, n, dphi) = c.frenet(p.x, p.y, 0.1 + TAU, Some(3.0));
        assert!((s - 600.5).abs() < 1e-8 && (n - 2.0).abs() < 1e-8);
        assert!(
            (dphi - (0.1 - wrap_to_pi(c.heading(600.5)))).abs() < 1e-9,
            "{dphi}"
        );
        let p = c.pose(225.0, -1.0);
        let (_, _, dphi) = c.frenet(p.x, p.y, p.psi - 0.2, None);
        assert!((dphi + 0.2).abs() < 1e-9);
    }

    #[test]
    fn segments_that_do_not_close_are_refused() {
        let segs = [
            Segment::Straight { length: 10.0 },
            Segment::Arc {
                length: 5.0,
                kappa: 0.1,
            },
        ];
        let e = Path::from_segments(Pose::default(), &segs, 0.25).unwrap_err();
        assert!(matches!(e, PathError::NotClosed { .. }), "{e}");
        let e = Path::from_segments(Pose::default(), &oval_segments(), 0.0).unwrap_err();
        assert_eq!(e, PathError::BadSampleSpacing(0.0));
        let bad = [Segment::Straight { length: -1.0 }];
        assert!(matches!(
            Path::from_segments(Pose::default(), &bad, 0.25),
            Err(PathError::BadSegment { index: 0, .. })
        ));
    }

    fn circle_points(r: f64, m: usize, cx: f64, cy: f64) -> Vec<(f64, f64)> {
        (0..m)
            .map(|i| {
                let a = TAU * i as f64 / m as f64;
                (cx + r * a.sin(), cy - r * a.cos())
            })
            .collect()
    }

    #[test]
    fn spline_through_a_circle_recovers_its_curvature_and_closes() {
        let r = 40.0;
        let c = Path::from_points_periodic(&circle_points(r, 120, 5.0, 40.0), 0.25).unwrap();
        assert!(
            (c.length() - TAU * r).abs() < 1e-4 * TAU * r,
            "L = {}",
            c.length()
        );
        assert!((c.total_turn() - TAU).abs() < 1e-12);
        let kmax = (0..c.num_samples())
            .map(|i| (c.sample(i).kappa - 1.0 / r).abs())
            .fold(0.0, f64::max);
        assert!(kmax < 1e-3 / r, "max |κ − 1/R| = {kmax}");
        // Exactly closed: the path at L⁻ meets the first point.
        let (x0, y0) = c.point(0.0);
        let (xe, ye) = c.point(c.length() - 1e-9);
        assert!((x0 - 5.0).abs() < 1e-12 && y0.abs() < 1e-12);
        assert!((xe - x0).hypot(ye - y0) < 1e-8);
        // On the circle everywhere, and projection round-trips.
        for k in 0..200 {
            let (x, y) = c.point(k as f64 * 1.2345);
            assert!(((x - 5.0).hypot(y - 40.0) - r).abs() < 1e-4);
        }
        let mut rng = StdRng::seed_from_u64(3);
        assert_round_trips(&c, &mut rng, 6.0, 400);
    }

    #[test]
    fn spline_through_a_clockwise_curve_turns_negative() {
        let mut pts = circle_points(30.0, 50, 0.0, 30.0);
        pts.reverse();
        pts.push(pts[0]); // a repeated closing point is accepted
        let c = Path::from_points_periodic(&pts, 0.5).unwrap();
        assert!((c.total_turn() + TAU).abs() < 1e-12);
        assert!(c.kappa(3.0) < 0.0);
    }

    #[test]
    fn from_samples_rebuilds_a_path() {
        let oval = Track::oval().centerline;
        let n = 1200;
        let l = oval.length();
        let samples: Vec<PathSample> = (0..n)
            .map(|i| {
                let s = i as f64 * l / n as f64;
                let (x, y) = oval.point(s);
                // Headings wrapped to (−π, π]: the constructor unwraps them.
                let psi = wrap_to_pi(oval.heading(s));
                PathSample {
                    x,
                    y,
                    psi,
                    kappa: oval.kappa(s),
                }
            })
            .collect();
        let c = Path::from_samples(l, &samples).unwrap();
        assert!((c.total_turn() - TAU).abs() < 1e-12);
        for s in [1.0, 151.3, 280.0, 477.7, 600.9] {
            let (a, b) = (c.point(s), oval.point(s));
            assert!((a.0 - b.0).hypot(a.1 - b.1) < 1e-5, "s = {s}");
        }
        let e = Path::from_samples(l * 1.1, &samples).unwrap_err();
        assert!(matches!(e, PathError::NonUniform { .. }), "{e}");
    }

    #[test]
    fn off_track_beyond_the_half_width() {
        let t = Track::oval();
        assert!(!t.is_off_track(6.0) && !t.is_off_track(-5.99));
        assert!(t.is_off_track(6.01) && t.is_off_track(-6.5));
    }
}
