//! The offline tools and the mathematics: `turret sim`'s refusals and divergence (`cli`), the paper's Section
//! VI-B claims through `turret sim` (`closed_loop`) and through the library (`math_closed_loop`), the two
//! independent derivations of the dynamics (`math_crosscheck`), `turret replay` of offline runs (`replay`) and
//! `turret sweep` (`sweep`). No real-time pair and no timing is measured here: every result is deterministic,
//! so two tests running side by side only take longer.

mod cli;
mod closed_loop;
mod math_closed_loop;
mod math_crosscheck;
mod replay;
mod sweep;
