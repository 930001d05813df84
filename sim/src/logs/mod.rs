//! Log formats other tools read: CARMEN laser logs and Kümmerle-style relations.

pub mod carmen;
pub mod relations;

/// The whitespace-separated words of a line as finite numbers, or `None` when one is not.
pub fn finite_numbers(line: &str) -> Option<Vec<f64>> {
    line.split_whitespace().map(|w| w.parse::<f64>().ok().filter(|v| v.is_finite())).collect()
}
