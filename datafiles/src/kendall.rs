//! Kendall order consistency (the LAVL paper's value metric; docs/lavl.md): along a trajectory
//! `s_0 .. s_T` that reaches its goal `g`, the fraction of pairs `i < j` whose values increase,
//! `2 / (T (T + 1)) * #{i < j : V(s_j, g) > V(s_i, g)}`. Ties count as not increasing.

/// The consistency of one trajectory's values; `None` for fewer than two states, which have no
/// pair (such trajectories are left out of every mean).
pub fn order_consistency(values: &[f64]) -> Option<f64> {
    let n = values.len();
    if n < 2 {
        return None;
    }
    // O(n^2): evaluation trajectories are at most a few thousand rows.
    let mut increasing = 0usize;
    for i in 0..n {
        increasing += values[i + 1..].iter().filter(|&&v| v > values[i]).count();
    }
    let t = (n - 1) as f64;
    Some(2.0 * increasing as f64 / (t * (t + 1.0)))
}

/// The consistency over the successful episodes of a trajectories file.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Mean over episodes.
    pub mean: f64,
    /// Population standard deviation over episodes.
    pub std: f64,
    /// Smallest episode value.
    pub min: f64,
    /// Largest episode value.
    pub max: f64,
    /// Episodes counted (successful, with two or more states).
    pub episodes: usize,
}

/// Summarises [`order_consistency`] over the episodes `offsets[e]..offsets[e + 1]` of `values`
/// whose `success[e]` is true; `None` when no episode counts. Panics if `offsets` and `success`
/// disagree with `values` (callers check the file contract first).
pub fn summarise(values: &[f64], offsets: &[usize], success: &[bool]) -> Option<Summary> {
    assert_eq!(
        offsets.len(),
        success.len() + 1,
        "one offset per episode, plus the end"
    );
    let ks: Vec<f64> = success
        .iter()
        .enumerate()
        .filter(|(_, s)| **s)
        .filter_map(|(e, _)| order_consistency(&values[offsets[e]..offsets[e + 1]]))
        .collect();
    if ks.is_empty() {
        return None;
    }
    let n = ks.len() as f64;
    let mean = ks.iter().sum::<f64>() / n;
    let std = (ks.iter().map(|k| (k - mean).powi(2)).sum::<f64>() / n).sqrt();
    Some(Summary {
        mean,
        std,
        min: ks.iter().copied().fold(f64::INFINITY, f64::min),
        max: ks.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        episodes: ks.len(),
    })
}
