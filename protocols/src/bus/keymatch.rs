//! Key-expression matching for the in-memory bus: `*` matches one segment, `**` any number
//! (zero included), anything else matches itself.

/// Whether the concrete `key` matches the expression `key_expr`.
pub fn matches(key_expr: &str, key: &str) -> bool {
    let pattern: Vec<&str> = key_expr.split('/').collect();
    let segments: Vec<&str> = key.split('/').collect();
    match_from(&pattern, &segments)
}

fn match_from(pattern: &[&str], segments: &[&str]) -> bool {
    match pattern.split_first() {
        None => segments.is_empty(),
        Some((&"**", rest)) => (0..=segments.len()).any(|skip| match_from(rest, &segments[skip..])),
        Some((first, rest)) => match segments.split_first() {
            Some((segment, remaining)) => (*first == "*" || first == segment) && match_from(rest, remaining),
            None => false,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::matches;

    #[test]
    fn wildcards_match_as_in_zenoh() {
        assert!(matches("swarm/lab/robot/*/probe", "swarm/lab/robot/3/probe"));
        assert!(!matches("swarm/lab/robot/*/probe", "swarm/lab/robot/3/task"));
        assert!(!matches("swarm/lab/robot/*/probe", "swarm/lab/robot/3/x/probe"));
        assert!(matches("swarm/lab/**", "swarm/lab/robot/3/probe"));
        assert!(matches("swarm/lab/**", "swarm/lab"));
        assert!(matches("a/**/c", "a/b/b/c"));
        assert!(!matches("a/**/c", "a/b/d"));
        assert!(matches("exact/key", "exact/key"));
        assert!(!matches("exact/key", "exact/key2"));
    }
}
