//! docs/drivers.md: `turret driver-check` against plant-emu and the Python driver in both timings, broken drivers,
//! the timing attribute of the contract (`contract`, each with a pair under `turret_tests::rt_lock()`), and the C
//! header and Python mirrors against the Rust layout, the C life lock (`layout`, compile and run small programs,
//! no lock).

mod contract;
mod layout;
