//! The measured quantities of a run, the ONE list: each is an HdrHistogram interval log `<name>.hlog`, a key of
//! `Summary.metrics` and a timing column of trace.csv. The controller records the first four, the plant the
//! last two, each in this order (the histogram index of its interval-log set).

/// (name = hlog file stem = `Summary.metrics` key, trace.csv column).
pub const METRICS: [(&str, &str); 6] = [
    ("wake_latency", "wake_latency_ns"),
    ("compute_time", "compute_ns"),
    ("response_time", "response_ns"),
    ("state_age", "state_age_ns"),
    ("round_trip", "round_trip_ns"),
    ("plant_wake_latency", "plant_wake_ns"),
];

/// Every metric name, the controller's then the plant's.
pub const NAMES: [&str; 6] = [METRICS[0].0, METRICS[1].0, METRICS[2].0, METRICS[3].0, METRICS[4].0, METRICS[5].0];

/// The controller's metrics, in the order of its histogram set.
pub const CONTROLLER: [&str; 4] = [NAMES[0], NAMES[1], NAMES[2], NAMES[3]];

/// The plant's metrics, in the order of its histogram set.
pub const PLANT: [&str; 2] = [NAMES[4], NAMES[5]];
