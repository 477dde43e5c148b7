//! Fuzzed configuration documents (bad input gets a clear
//! error naming the key, never a panic): generated TOML with the real keys and invented ones,
//! values of every type (NaN, infinities, huge and negative numbers, strings, arrays, nested tables) and
//! mangled text. Properties: parsing never panics; a well-formed TOML document that is refused names a dotted
//! key that the document holds; a document with a syntax error is refused naming its line; every accepted
//! document round-trips through what `turret config` prints (`Config::to_toml_string`) to the same
//! configuration.

use proptest::prelude::*;
use toml::{Table, Value};
use turret_config::{Config, ConfigError};

/// (section, key, default value) of every key of the embedded defaults.
fn known_keys() -> Vec<(String, String, Value)> {
    let Value::Table(root) = Value::try_from(Config::default()).unwrap() else { unreachable!() };
    let mut out = Vec::new();
    for (section, v) in root {
        if let Value::Table(t) = v {
            for (k, dv) in t {
                out.push((section.clone(), k, dv));
            }
        }
    }
    out
}

fn scalar() -> impl Strategy<Value = Value> {
    prop_oneof![
        any::<i64>().prop_map(Value::Integer),
        (-5i64..5).prop_map(Value::Integer),
        any::<f64>().prop_map(Value::Float),
        prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), Just(0.0), Just(-0.0), Just(1e300)]
            .prop_map(Value::Float),
        any::<bool>().prop_map(Value::Boolean),
        "[a-z_ ./-]{0,12}".prop_map(Value::String),
        prop_oneof![Just("arc"), Just("lqr"), Just("arc-paper"), Just("zero"), Just("hold"), Just("exit")]
            .prop_map(|s| Value::String(s.into())),
    ]
}

fn value() -> impl Strategy<Value = Value> {
    scalar().prop_recursive(2, 8, 4, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
            prop::collection::btree_map("[a-z_]{1,8}", inner, 0..3).prop_map(|m| Value::Table(m.into_iter().collect())),
        ]
    })
}

/// A value near the default of a known key, same type, so that many documents are accepted.
fn near(default: &Value) -> BoxedStrategy<Value> {
    match default {
        Value::Float(d) => {
            let d = *d;
            prop_oneof![Just(d), (0.5f64..2.0).prop_map(move |f| d * f), any::<f64>()].prop_map(Value::Float).boxed()
        }
        Value::Integer(d) => {
            let d = *d;
            prop_oneof![Just(d), (0i64..3).prop_map(move |f| d.saturating_mul(f)), any::<i64>()]
                .prop_map(Value::Integer)
                .boxed()
        }
        Value::Array(a) if !a.is_empty() => {
            let items: Vec<BoxedStrategy<Value>> = a.iter().map(near).collect();
            items.prop_map(Value::Array).boxed()
        }
        other => Just(other.clone()).boxed(),
    }
}

#[derive(Debug, Clone)]
enum Entry {
    /// A known key with a value near its default.
    Near(usize),
    /// A known key with an arbitrary value.
    Any(usize, Value),
    /// A known section with an invented key.
    Invented(usize, String, Value),
    /// An invented top-level key.
    Top(String, Value),
}

fn document() -> impl Strategy<Value = (Table, Vec<String>)> {
    let keys = known_keys();
    let n = keys.len();
    let entry = prop_oneof![
        6 => (0..n).prop_map(Entry::Near),
        2 => (0..n, value()).prop_map(|(i, v)| Entry::Any(i, v)),
        1 => (0..n, "[a-z_]{1,10}", value()).prop_map(|(i, k, v)| Entry::Invented(i, k, v)),
        1 => ("[a-z_]{1,10}", value()).prop_map(|(k, v)| Entry::Top(k, v)),
    ];
    prop::collection::vec(entry, 0..8).prop_flat_map(move |entries| {
        let keys = keys.clone();
        let strategies: Vec<BoxedStrategy<(String, String, Value)>> = entries
            .into_iter()
            .map(|e| match e {
                Entry::Near(i) => {
                    let (s, k, d) = keys[i].clone();
                    near(&d).prop_map(move |v| (s.clone(), k.clone(), v)).boxed()
                }
                Entry::Any(i, v) => Just((keys[i].0.clone(), keys[i].1.clone(), v)).boxed(),
                Entry::Invented(i, k, v) => Just((keys[i].0.clone(), k, v)).boxed(),
                Entry::Top(k, v) => Just((String::new(), k, v)).boxed(),
            })
            .collect();
        strategies.prop_map(|kvs| {
            let mut root = Table::new();
            let mut paths = Vec::new();
            for (section, k, v) in kvs {
                if section.is_empty() {
                    if root.contains_key(&k) {
                        continue;
                    }
                    paths.push(k.clone());
                    root.insert(k, v);
                } else {
                    let Value::Table(t) = root.entry(section.clone()).or_insert_with(|| Value::Table(Table::new()))
                    else {
                        continue;
                    };
                    paths.push(format!("{section}.{k}"));
                    t.insert(k, v);
                }
            }
            (root, paths)
        })
    })
}

/// Does the refusal name a real key: one the document holds (or one above or below it), or, for a rule that
/// ties several keys together, a key of the configuration itself?
fn names_a_key_of(e: &ConfigError, paths: &[String]) -> bool {
    let key = e.key.as_str();
    let related = |p: &str| key == p || key.starts_with(&format!("{p}.")) || p.starts_with(&format!("{key}."));
    let known = known_keys();
    !key.is_empty()
        && (paths.iter().any(|p| related(p))
            || known.iter().any(|(s, k, _)| {
                let p = format!("{s}.{k}");
                key == p || key.starts_with(&format!("{p}.")) || key.starts_with(&format!("{p}["))
            }))
}

fn check_round_trip(c: &Config) {
    let printed = c.to_toml_string();
    let again = Config::from_toml_str(&printed)
        .unwrap_or_else(|e| panic!("what `turret config` printed is refused: {e}\n{printed}"));
    assert_eq!(&again, c, "round trip through `turret config` changed the configuration:\n{printed}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 768, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn generated_documents_are_accepted_and_round_trip_or_refused_naming_their_key(
        (doc, paths) in document()
    ) {
        let text = toml::to_string(&doc).unwrap();
        match Config::from_toml_str(&text) {
            Ok(c) => check_round_trip(&c),
            Err(e) => prop_assert!(
                names_a_key_of(&e, &paths),
                "refusal `{e}` (key `{}`) names none of the document's keys {paths:?}:\n{text}", e.key
            ),
        }
    }

    #[test]
    fn mangled_text_never_panics_and_a_refusal_says_where(
        (doc, _paths) in document(),
        cut in any::<prop::sample::Index>(),
        insert in "[\\[\\]=\"'.,{}#\\n a-z0-9]{0,6}",
    ) {
        let text = toml::to_string(&doc).unwrap();
        let mut at = cut.index(text.len() + 1);
        while !text.is_char_boundary(at) {
            at -= 1;
        }
        let mangled = format!("{}{}{}", &text[..at], insert, &text[at..]);
        match Config::from_toml_str(&mangled) {
            Ok(c) => check_round_trip(&c),
            Err(e) => {
                let s = e.to_string();
                prop_assert!(!s.is_empty());
                prop_assert!(
                    !e.key.is_empty() || s.contains("line "),
                    "a refusal without a key must name the line: `{s}`\n{mangled}"
                );
            }
        }
    }
}

#[test]
fn the_generator_reaches_both_outcomes() {
    // A fuzz test whose documents were all refused (or all accepted) would prove little: check both occur.
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let (mut ok, mut refused) = (0, 0);
    for _ in 0..400 {
        let (doc, _) = document().new_tree(&mut runner).unwrap().current();
        match Config::from_toml_str(&toml::to_string(&doc).unwrap()) {
            Ok(_) => ok += 1,
            Err(_) => refused += 1,
        }
    }
    assert!(ok > 20 && refused > 20, "accepted {ok}, refused {refused}");
}
