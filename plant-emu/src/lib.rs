//! Truth physics of the marching turret-barrel in physical form.
