//! Provenance: the versions of this tool and of the engines it links, for every output, and the
//! stable hash that names what determines an output.

use serde_json::{Value, json};

/// Version of a linked crate, as recorded from Cargo.lock at build time.
pub fn dep_version(name: &str) -> &'static str {
    env!("QUADPULLEY_DEP_VERSIONS")
        .split(',')
        .filter_map(|kv| kv.split_once('='))
        .find(|(k, _)| *k == name)
        .map_or("?", |(_, v)| v)
}

/// Versions of this tool and the engines it links.
pub fn versions() -> Value {
    let mut m = serde_json::Map::new();
    m.insert("quadpulley".into(), json!(env!("CARGO_PKG_VERSION")));
    for kv in env!("QUADPULLEY_DEP_VERSIONS")
        .split(',')
        .filter(|s| !s.is_empty())
    {
        if let Some((k, v)) = kv.split_once('=') {
            m.insert(k.into(), json!(v));
        }
    }
    m.insert("rustc".into(), json!(env!("QUADPULLEY_RUSTC")));
    Value::Object(m)
}

/// FNV-1a, 64 bit, as 16 hex digits: stable across versions and platforms. It names what
/// determines an output (a sweep's plan, a run's ID, a staging folder's target), so it lives
/// here, below every stage that uses it.
pub fn fnv_hex(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}
