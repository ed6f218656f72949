//! Evaluation metrics on value functions.

/// Kendall order consistency (docs/lavl.md 10): the fraction of pairs `i < j` along a trajectory
/// with `V(s_j, g) > V(s_i, g)`, i.e. the count scaled by `2 / (T (T + 1))` where `T + 1` =
/// states.
pub fn kendall_order_consistency(values: &[f32]) -> f64 {
    let n = values.len();
    if n < 2 {
        return 1.0;
    }
    let mut good = 0usize;
    for i in 0..n {
        for j in i + 1..n {
            if values[j] > values[i] {
                good += 1;
            }
        }
    }
    let t = (n - 1) as f64;
    good as f64 * 2.0 / (t * (t + 1.0))
}
