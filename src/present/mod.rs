//! Terminal text, in one place: the run summary and verdicts, the part's
//! shares ([`summary`]), the comparison's headline and table ([`compare`]), the input drivers
//! ([`drivers`]), the sweep's grid ([`sweep`]), the tune's summary
//! ([`tune`]) and the time-step pilot's choice and accuracy table
//! ([`accuracy`]), `grindmc check`'s table ([`check`]) and the lines around a run's
//! tables ([`run`]); numbers by [`crate::numbers`]' rules. The CLI prints what these return; the report's tables use
//! the same cells. A change of how a share or a force is printed is made
//! here.

pub mod accuracy;
pub mod belt_life;
pub mod check;
pub mod compare;
pub mod drivers;
pub mod rare;
pub mod run;
pub mod summary;
pub mod surface;
pub mod sweep;
pub mod tune;
