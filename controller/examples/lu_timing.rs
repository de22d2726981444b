//! Timing of `controller::dense` against nalgebra on `8 × 8` matrices near the identity (the
//! particles' Newton and chord matrices look like that): factor and solve, a further solve
//! with the same factor, and the inverse, in ns each.
//! `taskset -c 1 cargo run --release -p controller --example lu_timing`

use std::hint::black_box;
use std::time::Instant;

use controller::dense::{self, Lu};
use nalgebra::{SMatrix, SVector};
use rand::{RngExt, SeedableRng, rngs::StdRng};

type M8 = SMatrix<f64, 8, 8>;
type V8 = SVector<f64, 8>;

fn main() {
    let mut rng = StdRng::seed_from_u64(1);
    let mats: Vec<M8> = (0..1024)
        .map(|_| M8::identity() + M8::from_fn(|_, _| rng.random_range(-0.15..0.15)))
        .collect();
    let rhs: Vec<V8> = (0..1024)
        .map(|_| V8::from_fn(|_, _| rng.random_range(-0.5..0.5)))
        .collect();
    let reps = 2000;
    for round in 0..3 {
        let t = Instant::now();
        let mut acc = 0.0;
        for _ in 0..reps {
            for (a, b) in mats.iter().zip(&rhs) {
                acc += black_box(a).lu().solve(black_box(b)).unwrap()[3];
            }
        }
        let na = t.elapsed().as_nanos() as f64 / (reps * 1024) as f64;
        let t = Instant::now();
        for _ in 0..reps {
            for (a, b) in mats.iter().zip(&rhs) {
                acc += Lu::new(black_box(a)).solve(black_box(b)).unwrap()[3];
            }
        }
        let ours = t.elapsed().as_nanos() as f64 / (reps * 1024) as f64;
        let lus: Vec<_> = mats.iter().map(|a| a.lu()).collect();
        let our_lus: Vec<_> = mats.iter().map(Lu::new).collect();
        let t = Instant::now();
        for _ in 0..reps {
            for (f, b) in lus.iter().zip(&rhs) {
                acc += f.solve(black_box(b)).unwrap()[3];
            }
        }
        let na_s = t.elapsed().as_nanos() as f64 / (reps * 1024) as f64;
        let t = Instant::now();
        for _ in 0..reps {
            for (f, b) in our_lus.iter().zip(&rhs) {
                acc += f.solve(black_box(b)).unwrap()[3];
            }
        }
        let our_s = t.elapsed().as_nanos() as f64 / (reps * 1024) as f64;
        let t = Instant::now();
        for _ in 0..reps / 4 {
            for a in &mats {
                acc += black_box(a).try_inverse().unwrap()[(2, 3)];
            }
        }
        let na_i = t.elapsed().as_nanos() as f64 / (reps / 4 * 1024) as f64;
        let t = Instant::now();
        for _ in 0..reps / 4 {
            for a in &mats {
                acc += dense::inverse(black_box(a)).unwrap()[(2, 3)];
            }
        }
        let our_i = t.elapsed().as_nanos() as f64 / (reps / 4 * 1024) as f64;
        println!(
            "round {round}: factor+solve nalgebra {na:.0} ns, ours {ours:.0}; solve {na_s:.0} / {our_s:.0}; inverse {na_i:.0} / {our_i:.0}  ({acc:.3})"
        );
    }
}
