//! Log formats other tools read: CARMEN laser logs and Kümmerle-style relations.

pub mod carmen;
pub mod relations;
