//! Helpers shared by the integration tests: locating the release binaries, unique service prefixes.
