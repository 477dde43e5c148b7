//! `turret report` on synthetic run directories with known values (`fixture`): exact figures and bad input
//! (`cli`), damaged files (`fuzz`, proptest), and PyPI's HdrHistogram reader against ours (`hlog_python`). No
//! real-time pair; each test writes its own directory.

mod cli;
mod fixture;
mod fuzz;
mod hlog_python;
