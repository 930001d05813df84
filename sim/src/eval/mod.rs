//! Evaluation of the agent's odometry and fusion: trajectory metrics and the runs behind
//! `swarm-eval` (CARMEN logs, recorded simulator runs).

pub mod carmen;
pub mod metrics;
pub mod replay;

/// The median of some values (`None` when there are none).
pub fn median(values: &[f64]) -> Option<f64> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    let mid = sorted.len() / 2;
    Some(if sorted.len() % 2 == 0 { 0.5 * (sorted[mid - 1] + sorted[mid]) } else { sorted[mid] })
}
