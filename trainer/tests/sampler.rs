//! Goal samplers against their definitions (docs/ogbench.md 4.2, docs/lavl.md 5).

use std::path::Path;

use lavl_trainer::data::Dataset;
use lavl_trainer::rng::Rng;
use lavl_trainer::sampler::{BatchIndices, BatchSpec, GoalMix, GoalSampler};

/// Episodes of the given row counts, obs = row index.
fn episodes(lengths: &[usize]) -> Dataset {
    let mut term = Vec::new();
    for &l in lengths {
        for t in 0..l {
            term.push(t + 1 == l);
        }
    }
    let n = term.len();
    Dataset::from_arrays(
        Path::new("test"),
        (0..n).map(|i| i as f32).collect(),
        1,
        vec![0.0; n],
        1,
        term,
    )
    .unwrap()
}

const N: usize = 100_000;

fn goal_mix(p_cur: f64, p_traj: f64, p_rand: f64, geom: bool) -> GoalMix {
    GoalMix {
        p_cur,
        p_traj,
        p_rand,
        geom,
    }
}

fn sampler(d: &Dataset) -> GoalSampler<'_> {
    GoalSampler {
        data: d,
        discount: 0.99,
    }
}

/// How often `draw` gives each row in `N` draws from a sampler over episodes of `lengths`, with
/// the RNG seeded by `seed`.
fn histogram<const K: usize>(
    lengths: &[usize],
    seed: u64,
    draw: impl Fn(&GoalSampler<'_>, &mut Rng) -> usize,
) -> [usize; K] {
    let d = episodes(lengths);
    let (s, mut rng) = (sampler(&d), Rng::new(seed));
    let mut counts = [0; K];
    for _ in 0..N {
        counts[draw(&s, &mut rng)] += 1;
    }
    counts
}

/// The mean row of a histogram.
fn mean_row(counts: &[usize]) -> f64 {
    let total: usize = counts.iter().sum();
    let weighted: f64 = counts
        .iter()
        .enumerate()
        .map(|(i, &c)| i as f64 * c as f64)
        .sum();
    weighted / total as f64
}

#[test]
fn geometric_future_has_mean_one_over_p_and_stops_at_the_last_valid_row() {
    let d = episodes(&[5001]);
    let s = sampler(&d);
    let mut rng = Rng::new(1);
    let mean = (0..N)
        .map(|_| s.geometric_future(0, &mut rng) as f64)
        .sum::<f64>()
        / N as f64;
    assert!((mean - 100.0).abs() < 2.0, "mean offset {mean}");
    // Near the end everything is clipped to F = 4999, never the invalid row 5000.
    for _ in 0..1000 {
        let g = s.geometric_future(4990, &mut rng);
        assert!((4991..=4999).contains(&g), "{g}");
    }
    assert_eq!(s.geometric_future(4999, &mut rng), 4999);
}

#[test]
fn uniform_future_is_uniform_on_idx_plus_one_to_final() {
    // Row 12 (second episode, F = 30): goals uniform on 13..=30, with the rounding halving ends.
    let counts: [usize; 32] = histogram(&[11, 21], 2, |s, rng| s.uniform_future(12, rng));
    assert_eq!(counts[..13].iter().sum::<usize>(), 0);
    assert_eq!(counts[31], 0, "the invalid last row is never a goal");
    let mean = mean_row(&counts);
    assert!((mean - 21.5).abs() < 0.1, "mean {mean}");
    // Interior values are equally likely (each ~ 1/17 of the mass).
    for &c in &counts[14..30] {
        let f = c as f64 / N as f64;
        assert!((f - 1.0 / 17.0).abs() < 0.006, "{f}");
    }
    // At the last valid row the goal is the row itself (counts as success).
    let d = episodes(&[11, 21]);
    assert_eq!(sampler(&d).uniform_future(30, &mut Rng::new(2)), 30);
}

#[test]
fn random_goals_are_uniform_over_valid_rows() {
    let counts: [usize; 7] = histogram(&[3, 4], 3, |s, rng| s.random(rng));
    assert_eq!(counts[2] + counts[6], 0, "invalid rows are never drawn");
    for &i in &[0, 1, 3, 4, 5] {
        let f = counts[i] as f64 / N as f64;
        assert!((f - 0.2).abs() < 0.01, "row {i}: {f}");
    }
}

#[test]
fn mixture_matches_its_probabilities() {
    let d = episodes(&[2001, 2001]);
    let s = sampler(&d);
    let mut rng = Rng::new(4);
    let mix = goal_mix(0.2, 0.5, 0.3, true);
    let (mut cur, mut same_traj, mut other) = (0, 0, 0);
    for _ in 0..N {
        let g = s.mixture(500, &mix, &mut rng);
        if g == 500 {
            cur += 1;
        } else if (501..2000).contains(&g) {
            same_traj += 1;
        } else {
            other += 1;
        }
    }
    let f = |c: usize| c as f64 / N as f64;
    // Random goals land in the same episode after row 500 with probability ~0.375.
    assert!((f(cur) - 0.2).abs() < 0.01, "cur {}", f(cur));
    assert!(
        (f(same_traj) - (0.5 + 0.3 * 1499.0 / 4000.0)).abs() < 0.01,
        "traj {}",
        f(same_traj)
    );
    assert!(
        (f(other) - 0.3 * 2501.0 / 4000.0).abs() < 0.01,
        "other {}",
        f(other)
    );
    let always_cur = goal_mix(1.0, 0.0, 0.0, false);
    assert_eq!(s.mixture(7, &always_cur, &mut rng), 7);
}

#[test]
fn hierarchical_batch_targets_rewards_and_random_goals() {
    let d = episodes(&[101, 51, 201]);
    let spec = BatchSpec {
        batch_size: 20_000,
        value_mix: goal_mix(0.2, 0.5, 0.3, true),
        actor_mix: goal_mix(0.0, 0.5, 0.5, false),
        discount: 0.99,
        subgoal_steps: 25,
        gc_negative: true,
        hierarchical: true,
        random_goals: true,
    };
    let mut rng = Rng::new(5);
    let b = BatchIndices::sample(&d, &spec, &mut rng);
    let last = |i: usize| d.final_valid_row[i] as usize;
    let mut successes = 0;
    let mut random_high = 0;
    for r in 0..spec.batch_size {
        let i = b.obs[r];
        assert!(d.valid_rows.contains(&(i as u32)));
        assert_eq!(b.next_obs[r], i + 1);
        let success = b.value_goals[r] == i;
        successes += success as usize;
        assert_eq!(b.rewards[r], if success { 0.0 } else { -1.0 });
        assert_eq!(b.masks[r], if success { 0.0 } else { 1.0 });
        assert_eq!(b.low_goals[r], (i + 25).min(last(i)));
        let g = b.high_goals[r];
        let t = b.high_targets[r];
        let same_episode_future = g > i && g <= last(i);
        if same_episode_future && t == (i + 25).min(g) {
            // trajectory goal (or a random goal that happens to coincide)
        } else {
            assert_eq!(t, (i + 25).min(last(i)), "random goal target");
            random_high += 1;
        }
        assert!(d.valid_rows.contains(&(b.random_goals[r] as u32)));
    }
    let fs = successes as f64 / spec.batch_size as f64;
    assert!(fs > 0.2 && fs < 0.25, "success fraction {fs}");
    let fr = random_high as f64 / spec.batch_size as f64;
    assert!(fr > 0.3 && fr < 0.5, "random high goals {fr}");
}

#[test]
fn same_seed_same_batch() {
    let d = episodes(&[101, 51]);
    let spec = BatchSpec {
        batch_size: 64,
        value_mix: goal_mix(0.2, 0.5, 0.3, true),
        actor_mix: goal_mix(0.0, 1.0, 0.0, false),
        discount: 0.99,
        subgoal_steps: 10,
        gc_negative: true,
        hierarchical: false,
        random_goals: false,
    };
    let a = BatchIndices::sample(&d, &spec, &mut Rng::new(9));
    let b = BatchIndices::sample(&d, &spec, &mut Rng::new(9));
    let c = BatchIndices::sample(&d, &spec, &mut Rng::new(10));
    assert_eq!(a, b);
    assert_ne!(a, c);
    // Uniform future goals: strictly after the row, except at the last valid row itself.
    assert!(
        a.actor_goals
            .iter()
            .zip(&a.obs)
            .all(|(&g, &i)| g > i || (g == i && d.final_valid_row[i] as usize == i))
    );
}
