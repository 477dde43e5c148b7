//! Nominal model of the marching turret-barrel in the paper's state-space form, and the control laws.
