//! Key expressions and the Zenoh session configuration shared by `bridge` and `watch`.

use crate::UsageError;
use std::path::Path;

/// `turret/<prefix>/<channel>`.
pub fn key(prefix: &str, channel: &str) -> String {
    format!("turret/{prefix}/{channel}")
}

/// A run's service prefix as one key-expression chunk: Zenoh reserves `*`, `$`, `?`, `#` and `/` separates
/// chunks, so those become `_`.
pub fn chunk_of(prefix: &str) -> String {
    let c: String = prefix.chars().map(|c| if matches!(c, '*' | '$' | '?' | '#' | '/') { '_' } else { c }).collect();
    if c.is_empty() { "_".into() } else { c }
}

/// The session's configuration: a JSON5 file when given (its TLS, access control ... are kept), then the
/// endpoints of the command line, and multicast scouting off unless the file turns it on (the bridge is found
/// by its address, not announced on the network).
pub fn session_config(
    file: Option<&Path>,
    mode: &str,
    listen: &[String],
    connect: &[String],
) -> anyhow::Result<zenoh::Config> {
    let mut config = match file {
        Some(path) => {
            zenoh::Config::from_file(path).map_err(|e| UsageError(format!("--zenoh-config {}: {e}", path.display())))?
        }
        None => {
            let mut c = zenoh::Config::default();
            c.insert_json5("scouting/multicast/enabled", "false").map_err(anyhow::Error::msg)?;
            c
        }
    };
    config.insert_json5("mode", &format!("{mode:?}")).map_err(anyhow::Error::msg)?;
    let json = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    if !listen.is_empty() {
        config
            .insert_json5("listen/endpoints", &json(listen))
            .map_err(|e| UsageError(format!("--listen {}: {e}", listen.join(","))))?;
    }
    if !connect.is_empty() {
        config
            .insert_json5("connect/endpoints", &json(connect))
            .map_err(|e| UsageError(format!("--connect {}: {e}", connect.join(","))))?;
    }
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_become_one_chunk() {
        assert_eq!(chunk_of("tt-run-1"), "tt-run-1");
        assert_eq!(chunk_of("a/b*c"), "a_b_c");
        assert_eq!(key("p", "loop"), "turret/p/loop");
    }

    #[test]
    fn the_example_config_parses_and_endpoints_apply() {
        let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("zenoh-bridge.example.json5");
        let c = session_config(Some(&example), "router", &[], &[]).unwrap();
        assert_eq!(c.get_json("access_control/enabled").unwrap(), "true");
        assert!(c.get_json("transport/link/tls/listen_certificate").unwrap().contains("bridge.crt"));
        let c = session_config(None, "router", &["tcp/127.0.0.1:7447".into()], &[]).unwrap();
        assert!(c.get_json("listen/endpoints").unwrap().contains("tcp/127.0.0.1:7447"));
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        let bad = session_config(None, "client", &[], &["nonsense".into()]);
        assert!(bad.is_err());
    }
}
