//! The pure cores held to the paper's formulas as `paper_tests` writes them out again, and to closed forms.
//! One test binary, so that `benches/scripts/mutants.sh` links once per mutant.

mod arc_law;
mod common;
mod lqr_design;
mod nominal_model;
mod solves;
mod truth_physics;
