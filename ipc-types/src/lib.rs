//! Zero-copy samples exchanged between `controller` and `plant-emu`, their service names and QoS.
