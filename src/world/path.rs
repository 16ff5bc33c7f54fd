//! Dotted field paths into a world (`mpc.horizon`, `obstacles.plates[1].at`,
//! `disturbances.wind_force_n[0]`): the one way sweeps, `--set`, `margin`, falsification and
//! error messages name a field.

use std::fmt;

/// One step of a path: a table key or an array index.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Segment {
    /// A key of a table.
    Key(String),
    /// An index into an array (0-based).
    Index(usize),
}

/// A dotted path: keys separated by `.`, each optionally followed by `[i]` indices.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FieldPath(pub Vec<Segment>);

impl FieldPath {
    /// Parses `a.b[1].c`; `Err` says why it is not a path.
    pub fn parse(path: &str) -> Result<Self, String> {
        let bad = || format!("`{path}` is not a dotted path (a.b[1].c)");
        let mut out = Vec::new();
        for part in path.split('.') {
            let (name, rest) = part
                .split_once('[')
                .map_or((part, None), |(n, r)| (n, Some(r)));
            if name.is_empty() {
                return Err(bad());
            }
            out.push(Segment::Key(name.to_string()));
            if let Some(rest) = rest {
                for idx in rest.split('[') {
                    let i = idx.strip_suffix(']').and_then(|i| i.parse().ok());
                    out.push(Segment::Index(i.ok_or_else(bad)?));
                }
            }
        }
        Ok(FieldPath(out))
    }

    /// The path one key deeper.
    pub fn key(&self, k: &str) -> Self {
        let mut p = self.clone();
        p.0.push(Segment::Key(k.to_string()));
        p
    }

    /// The path one index deeper.
    pub fn index(&self, i: usize) -> Self {
        let mut p = self.clone();
        p.0.push(Segment::Index(i));
        p
    }

    /// The value at this path, if there is one.
    pub fn get<'a>(&self, root: &'a toml::Value) -> Option<&'a toml::Value> {
        let mut cur = root;
        for seg in &self.0 {
            cur = match (cur, seg) {
                (toml::Value::Table(t), Segment::Key(k)) => t.get(k)?,
                (toml::Value::Array(a), Segment::Index(j)) => a.get(*j)?,
                _ => return None,
            };
        }
        Some(cur)
    }

    /// Sets the value at this path. Every step but the last must exist; a missing last key (an
    /// optional field left unset) is added, for the schema to judge. `Err` says why not.
    pub fn set(&self, root: &mut toml::Value, value: toml::Value) -> Result<(), String> {
        let mut cur = root;
        let n = self.0.len();
        for (i, seg) in self.0.iter().enumerate() {
            let last = i + 1 == n;
            cur = match (cur, seg) {
                (toml::Value::Table(t), Segment::Key(k)) => {
                    if !t.contains_key(k) {
                        if !last {
                            return Err(format!("`{self}`: the world has no field `{k}` there"));
                        }
                        t.insert(k.clone(), toml::Value::Float(0.0));
                    }
                    t.get_mut(k).expect("present")
                }
                (toml::Value::Array(a), Segment::Index(j)) => {
                    let len = a.len();
                    a.get_mut(*j).ok_or_else(|| {
                        format!("`{self}`: index {j} is out of range (length {len})")
                    })?
                }
                (_, Segment::Key(k)) => {
                    return Err(format!("`{self}`: `{k}` is not inside a table"));
                }
                (_, Segment::Index(j)) => {
                    return Err(format!("`{self}`: [{j}] is not inside an array"));
                }
            };
        }
        *cur = value;
        Ok(())
    }
}

impl fmt::Display for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, seg) in self.0.iter().enumerate() {
            match seg {
                Segment::Key(k) if i == 0 => write!(f, "{k}")?,
                Segment::Key(k) => write!(f, ".{k}")?,
                Segment::Index(j) => write!(f, "[{j}]")?,
            }
        }
        Ok(())
    }
}

impl std::str::FromStr for FieldPath {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::parse(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_display_get_set_round_trip() {
        let p = FieldPath::parse("obstacles.plates[1].x[0]").unwrap();
        assert_eq!(p.to_string(), "obstacles.plates[1].x[0]");
        assert_eq!(p.0.len(), 5);
        let mut v: toml::Value = toml::from_str(
            "[[obstacles.plates]]\nx = [1.0, 2.0]\n[[obstacles.plates]]\nx = [3.0, 4.0]\n",
        )
        .unwrap();
        assert_eq!(p.get(&v), Some(&toml::Value::Float(3.0)));
        p.set(&mut v, toml::Value::Float(9.0)).unwrap();
        assert_eq!(p.get(&v), Some(&toml::Value::Float(9.0)));
        assert!(
            FieldPath::parse("obstacles.plates[9].x")
                .unwrap()
                .set(&mut v, toml::Value::Float(0.0))
                .unwrap_err()
                .contains("out of range")
        );
        for bad in ["", "a..b", "a[x]", "a[1", ".a"] {
            assert!(FieldPath::parse(bad).is_err(), "{bad}");
        }
    }
}
