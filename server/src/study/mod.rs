//! The study: the shipped experiments run and compared with the paper and cat data
//! (`report`, its figures through `plot`; the held-out cat kinematics, `kinematics`) and
//! the acceptance checks of a set (`accept`).
//! It never imports the live server.
pub mod accept;
pub mod kinematics;
pub mod plot;
pub mod report;
