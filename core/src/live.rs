//! The live loop's core: the rule that turns recorded streams into the paper's synchronised samples
//! ([`export`]), and the per-frame correction of `track` ([`track`]).

pub mod export;
pub mod queue;
pub mod track;
