//! Reports of evaluations: the text table, the JSON document, PNG plots.

pub mod json;
pub mod plots;
pub mod table;
