//! The machining process: toolpaths of the paper's processes and the cutting forces along them.

pub mod cutting;
pub mod paths;
pub mod toolpath;
