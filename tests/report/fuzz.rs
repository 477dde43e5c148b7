//! The report's readers on truncated and corrupted files (a
//! broken input is named, never a panic): a synthetic run directory, then
//! one of its trace, hlog or status files cut at a random byte or overwritten with random bytes at a random
//! place, then `turret report --json`. Properties: never a panic or abort (exit 0 or 1 only); exit 1 comes with
//! problems that each name a file of the run; a problem about the damaged file names it, and for the
//! line-oriented trace and hlog files also a line.

use crate::fixture::*;
use proptest::prelude::*;

const FILES: [&str; 5] =
    ["trace.csv", "wake_latency.hlog", "response_time.hlog", "controller-status.json", "plant-status.json"];

#[derive(Debug, Clone)]
enum Damage {
    Truncate(prop::sample::Index),
    Overwrite(prop::sample::Index, Vec<u8>),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        any::<prop::sample::Index>().prop_map(Damage::Truncate),
        (any::<prop::sample::Index>(), prop::collection::vec(any::<u8>(), 1..24))
            .prop_map(|(i, b)| Damage::Overwrite(i, b)),
        (
            any::<prop::sample::Index>(),
            prop::collection::vec(prop::sample::select(b",\n-.e9xN#[]{}\":".to_vec()), 1..8)
        )
            .prop_map(|(i, b)| Damage::Overwrite(i, b)),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn damaged_run_files_are_named_never_a_panic(file in prop::sample::select(FILES.to_vec()), d in damage()) {
        let dir = Dir::new("fuzz");
        synthetic_run(dir.path(), 1);
        let p = dir.path().join(file);
        let mut bytes = std::fs::read(&p).unwrap();
        let original = bytes.clone();
        match &d {
            Damage::Truncate(i) => bytes.truncate(i.index(bytes.len())),
            Damage::Overwrite(i, b) => {
                let at = i.index(bytes.len());
                for (j, x) in b.iter().enumerate() {
                    match bytes.get_mut(at + j) {
                        Some(y) => *y = *x,
                        None => bytes.push(*x),
                    }
                }
            }
        }
        std::fs::write(&p, &bytes).unwrap();
        let out = turret_report(&[dir.path().to_str().unwrap(), "--json", "--no-plots"]);
        prop_assert!(!out.stderr.contains("panicked"), "{file} {d:?}: {}", out.stderr);
        prop_assert!(matches!(out.code, Some(0) | Some(1)), "{file} {d:?}: exit {:?}\n{}", out.code, out.stderr);
        if out.code == Some(1) {
            let v: serde_json::Value = serde_json::from_str(&out.stdout)
                .map_err(|e| TestCaseError::fail(format!("--json output is not JSON ({e}): {}", out.stdout)))?;
            let problems = v["problems"].as_array().cloned().unwrap_or_default();
            prop_assert!(!problems.is_empty(), "{file} {d:?}: exit 1 without problems: {}", out.stdout);
            for pr in &problems {
                let f = pr["file"].as_str().unwrap_or("");
                prop_assert!(!f.is_empty(), "a problem without its file: {pr}");
            }
            let about_it: Vec<_> = problems.iter().filter(|pr| pr["file"].as_str() == Some(file)).collect();
            if bytes != original && !about_it.is_empty() && !file.ends_with(".json") {
                // Line-oriented files: a damaged line is named, unless the file as a whole is gone or empty.
                let whole = bytes.is_empty() || about_it.iter().any(|pr| pr["line"].is_null() && {
                    let m = pr["message"].as_str().unwrap_or("");
                    m.contains("missing") || m.contains("empty") || m.contains("no ") || m.contains("header")
                });
                prop_assert!(whole || about_it.iter().any(|pr| pr["line"].is_u64()), "{file} {d:?}: no line in {about_it:?}");
            }
        }
    }
}
