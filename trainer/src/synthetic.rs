//! Synthetic datasets for tests and benchmarks (no downloads needed).

use std::path::Path;

use crate::data::Dataset;
use crate::rng::Rng;

/// Random-walk episodes shaped like antmaze (obs 29, action 8) for throughput benchmarks.
pub fn antmaze_shaped(episodes: usize, rows_per_episode: usize, seed: u64) -> Dataset {
    let (od, ad) = (29, 8);
    let mut rng = Rng::new(seed);
    let rows = episodes * rows_per_episode;
    let mut obs = Vec::with_capacity(rows * od);
    let mut act = Vec::with_capacity(rows * ad);
    let mut term = Vec::with_capacity(rows);
    for _ in 0..episodes {
        let mut s: Vec<f32> = (0..od).map(|_| rng.symmetric(1.0)).collect();
        for t in 0..rows_per_episode {
            let a: Vec<f32> = (0..ad).map(|_| rng.symmetric(1.0)).collect();
            obs.extend_from_slice(&s);
            act.extend_from_slice(&a);
            term.push(t + 1 == rows_per_episode);
            for (i, x) in s.iter_mut().enumerate() {
                *x += 0.1 * a[i % ad] + rng.symmetric(0.01);
            }
        }
    }
    Dataset::from_arrays(Path::new("synthetic-antmaze"), obs, od, act, ad, term)
        .expect("synthetic data is valid")
}

/// A 2-D point on the segment `x in [0, length]`, `y = 0`, moving `0.2 * a` per step with a noisy
/// behaviour policy that heads to a random target and picks a new one on arrival (a tiny
/// pointmaze "navigate" dataset).
pub fn point_line(episodes: usize, rows_per_episode: usize, length: f32, seed: u64) -> Dataset {
    let mut rng = Rng::new(seed);
    let rows = episodes * rows_per_episode;
    let mut obs = Vec::with_capacity(rows * 2);
    let mut act = Vec::with_capacity(rows * 2);
    let mut term = Vec::with_capacity(rows);
    for _ in 0..episodes {
        let mut x = rng.uniform() as f32 * length;
        let mut target = rng.uniform() as f32 * length;
        for t in 0..rows_per_episode {
            if (target - x).abs() < 0.2 {
                target = rng.uniform() as f32 * length;
            }
            let dir = (target - x).signum();
            let ax = (dir + rng.symmetric(0.5)).clamp(-1.0, 1.0);
            let ay = rng.symmetric(0.5);
            obs.extend_from_slice(&[x, 0.0]);
            act.extend_from_slice(&[ax, ay]);
            term.push(t + 1 == rows_per_episode);
            x = (x + 0.2 * ax).clamp(0.0, length);
        }
    }
    Dataset::from_arrays(Path::new("synthetic-point-line"), obs, 2, act, 2, term)
        .expect("synthetic data is valid")
}
