//! The wire's golden shapes: each message's keys and value types, as taken before the typed
//! wire replaced the hand-built JSON (#30), so that the change can be checked to keep them.
//!
//! A shape is JSON: an object's shape has its keys, each with its value's shape; an array's is
//! the shape of its first element (`[]` when empty); a scalar's is `"number"`, `"string"`,
//! `"bool"` or `"null"`.

use serde_json::{Map, Value};

/// The shape of `v`.
pub fn shape(v: &Value) -> Value {
    match v {
        Value::Null => "null".into(),
        Value::Bool(_) => "bool".into(),
        Value::Number(_) => "number".into(),
        Value::String(_) => "string".into(),
        Value::Array(a) => Value::Array(a.first().map(shape).into_iter().collect()),
        Value::Object(o) => Value::Object(o.iter().map(|(k, v)| (k.clone(), shape(v))).collect()),
    }
}

/// Where `now` differs from `golden`, one line per difference, each at its path. Keys must be
/// the same at every level; a value's type must be the same, except that a null (a value not
/// there yet, such as a servo's error before any target) stands for any type, and an empty
/// array for any array.
pub fn differences(path: &str, golden: &Value, now: &Value) -> Vec<String> {
    match (golden, now) {
        (Value::Object(g), Value::Object(n)) => objects(path, g, n),
        (Value::Array(g), Value::Array(n)) => match (g.first(), n.first()) {
            (Some(g), Some(n)) => differences(&format!("{path}[]"), g, n),
            _ => Vec::new(),
        },
        (g, n) if g == "null" || n == "null" || g == n => Vec::new(),
        (g, n) => vec![format!("{path}: was {g}, now {n}")],
    }
}

fn objects(path: &str, g: &Map<String, Value>, n: &Map<String, Value>) -> Vec<String> {
    let mut out = Vec::new();
    for (k, gv) in g {
        match n.get(k) {
            Some(nv) => out.extend(differences(&format!("{path}.{k}"), gv, nv)),
            None => out.push(format!("{path}.{k}: gone")),
        }
    }
    for k in n.keys().filter(|k| !g.contains_key(*k)) {
        out.push(format!("{path}.{k}: new"));
    }
    out
}

/// The golden file at `file` (under `server/tests/golden/`) against `now`, the shapes taken in
/// this run; with `SOFTARM_BLESS=1`, writes `now` there instead.
pub fn check(file: &str, now: &Value) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(file);
    if std::env::var_os("SOFTARM_BLESS").is_some() {
        std::fs::write(&path, serde_json::to_string_pretty(now).unwrap() + "\n").unwrap();
        return;
    }
    let golden: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let found = differences("", &golden, now);
    assert!(
        found.is_empty(),
        "the wire's shapes differ from {}:\n{}",
        path.display(),
        found.join("\n")
    );
}
