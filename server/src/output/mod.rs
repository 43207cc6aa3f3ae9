//! What leaves Felis: the time-series vocabulary (`channels`), Rerun logging and its
//! blueprint (`rerun_log`, `blueprint`), tables (`table`) and provenance.
pub mod blueprint;
pub mod channels;
pub mod provenance;
pub mod rerun_log;
pub mod table;
