//! World-file errors: where (file, line, column), which field (its dotted path), and why, in
//! the user's words.

/// A world-file error: where, which field, and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{file}:{}: field `{field}`: {message}", location(*.line, *.column))]
pub struct WorldError {
    /// File name (or `<built-in ...>`).
    pub file: String,
    /// 1-based line, when the field is in the file.
    pub line: Option<usize>,
    /// 1-based column, when the field is in the file.
    pub column: Option<usize>,
    /// Dotted path of the field (`mpc.horizon`, `obstacles.plates[1].at`), or `<file>`.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl WorldError {
    /// An error about `field` of the TOML `text` read from `file`, located by the field's path.
    pub fn at(text: &str, file: &str, field: &str, message: String) -> Self {
        let (line, column) = locate(text, field).map_or((None, None), |(l, c)| (Some(l), Some(c)));
        WorldError {
            file: file.into(),
            line,
            column,
            field: field.into(),
            message,
        }
    }
}

fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!("{l}:{c}"),
        (Some(l), None) => format!("{l}"),
        _ => "-".to_string(),
    }
}

/// A TOML or schema error as a [`WorldError`] with its line, column and field.
pub fn parse_error(text: &str, file: &str, e: &toml::de::Error) -> WorldError {
    let (line, column) = e.span().map_or((None, None), |s| {
        let (l, c) = line_col(text, s.start);
        (Some(l), Some(c))
    });
    let duplicate = e.message().starts_with("duplicate key");
    let field = e
        .span()
        .and_then(|s| {
            if duplicate {
                duplicate_key_path(text, s)
            } else {
                path_at(text, s.start)
            }
        })
        .or_else(|| backticked(e.message()))
        .unwrap_or_else(|| "<file>".into());
    let message = if duplicate {
        "this key is given twice in its table (TOML takes each key once)".to_string()
    } else {
        user_message_at(&field, e.message())
    };
    WorldError {
        file: file.into(),
        line,
        column,
        field,
        message,
    }
}

/// The values an enum field takes, by the field's last key (serde's own words for a non-string
/// value name the Rust type only; a unit test checks these lists against the schema).
pub(crate) const ENUM_FIELDS: &[(&str, &str)] = &[
    (
        "mode",
        "one of `rti`, `converged` (or for a sweep's gate `every`, `pass_rate`)",
    ),
    ("qp", "`clarabel` or `riccati`"),
    (
        "obstacle_method",
        "one of `potential`, `constraints`, `both`",
    ),
    ("plant", "`model` or `rapier`"),
    ("reference", "`goal` or `route`"),
    ("body", "`quadrotor` or `load`"),
    ("normal", "one of `x`, `y`, `z`"),
    (
        "objective",
        "one of `gate`, `clearance`, `self_collision`, `goal`, `tension`, `qp_failures`",
    ),
    ("stop", "`first` or `budget`"),
    ("expect", "`pass` or `fail`"),
];

/// A serde message in the user's words: no Rust type names.
pub fn user_message(m: &str) -> String {
    user_message_at("", m)
}

/// A serde or TOML message about `field` (a dotted path, or empty) in the user's words: what
/// the field must be and what it got, never a Rust type's name.
pub fn user_message_at(field: &str, m: &str) -> String {
    let last = field
        .rsplit('.')
        .next()
        .unwrap_or("")
        .split('[')
        .next()
        .unwrap_or("");
    let enum_words = || {
        ENUM_FIELDS
            .iter()
            .find(|(k, _)| *k == last)
            .map_or("a name (a string)".to_string(), |(_, w)| w.to_string())
    };
    let out = if m.contains("UDesSpec") || (last == "u_des" && m.contains("untagged enum")) {
        "must be \"hover\", \"paper\" or five numbers [f, M_x, M_y, M_z, tau]".to_string()
    } else if m.contains("untagged enum") {
        "has a value of a form this field does not take".to_string()
    } else if m.contains("floating-point number overflowed") {
        "is out of range: a number must lie within about +-1.8e308 (or be nan, inf)".to_string()
    } else if m.contains("integer number overflowed") || m.contains("u64 value was too large") {
        "is out of range: a whole number must lie within +-9.2e18".to_string()
    } else if let Some(rest) = m
        .strip_prefix("invalid type: ")
        .or_else(|| m.strip_prefix("invalid value: "))
        && let Some((got, exp)) = rest.rsplit_once(", expected ")
    {
        let exp = expected_words(exp, &enum_words);
        format!("must be {exp}, got {}", got_words(got))
    } else if let Some(rest) = m.strip_prefix("invalid length ")
        && let Some((n, exp)) = rest.split_once(", expected ")
        && exp.contains("fewer elements")
    {
        format!("has {n} values, more than this array takes")
    } else if let Some(rest) = m.strip_prefix("invalid length ")
        && let Some((n, exp)) = rest.split_once(", expected ")
    {
        let want = exp.strip_prefix("an array of length ").map_or_else(
            || expected_words(exp, &enum_words),
            |k| format!("an array of {k} values"),
        );
        format!("must be {want}, got {n} values")
    } else if let Some(rest) = m.strip_prefix("unknown variant ") {
        let (got, exp) = rest.split_once(", expected ").unwrap_or((rest, ""));
        let exp = exp.trim_start_matches("one of ");
        if exp.is_empty() {
            format!("must be {}, got {got}", enum_words())
        } else {
            format!(
                "must be {}{exp}, got {got}",
                if exp.contains(" or ") { "" } else { "one of " }
            )
        }
    } else if let Some(rest) = m.strip_prefix("unknown field ") {
        let (got, exp) = rest.split_once(", expected ").unwrap_or((rest, ""));
        if exp.is_empty() || exp.starts_with("nothing") {
            format!("unknown field {got}: this table takes no fields")
        } else {
            format!(
                "unknown field {got}: the fields here are {}",
                exp.trim_start_matches("one of ")
            )
        }
    } else if let Some(rest) = m.strip_prefix("missing field ") {
        format!("needs the field {rest}")
    } else if m.starts_with("wanted exactly 1 element")
        || m.contains("string only")
        || m.starts_with("wanted string or table")
    {
        format!("must be {}", enum_words())
    } else {
        m.to_string()
    };
    scrub(&out)
}

/// What serde's `expected ...` means in a user's words.
fn expected_words(exp: &str, enum_words: &dyn Fn() -> String) -> String {
    let exp = exp.trim();
    if exp.starts_with("struct ") || exp == "a map" {
        return "a table".into();
    }
    if exp.starts_with("enum ") || exp.contains("string only") || exp.contains("variant") {
        return enum_words();
    }
    match exp {
        "f64" | "f32" | "a floating point number" => "a number".into(),
        "usize" | "u64" | "u32" | "u16" | "u8" => "a whole number >= 0".into(),
        "i64" | "i32" | "i16" | "i8" | "isize" => "a whole number".into(),
        "a boolean" => "true or false".into(),
        "a sequence" => "an array".into(),
        "a string" => "a string".into(),
        e => match e.strip_prefix("an array of length ") {
            Some(k) => format!("an array of {k} values"),
            None => e.to_string(),
        },
    }
}

/// What serde's `invalid type: ...` got, in a user's words.
fn got_words(got: &str) -> String {
    let got = got.trim();
    for (rust, words) in [
        ("integer ", ""),
        ("floating point ", ""),
        ("boolean ", ""),
        ("string ", "the string "),
        ("character ", "the string "),
    ] {
        if let Some(v) = got.strip_prefix(rust) {
            return format!("{words}{}", v.trim_matches('`'));
        }
    }
    match got {
        "map" => "a table".into(),
        "sequence" => "an array".into(),
        "unit variant" | "unit value" | "newtype variant" | "tuple variant" | "struct variant" => {
            "a value of another kind".into()
        }
        g => g.to_string(),
    }
}

/// The last safety net: Rust type names that a message still holds, in words.
fn scrub(m: &str) -> String {
    let mut out = m.to_string();
    for (rust, words) in [
        ("f64", "number"),
        ("f32", "number"),
        ("usize", "whole number >= 0"),
        ("u64", "whole number >= 0"),
        ("u32", "whole number >= 0"),
        ("i64", "whole number"),
        ("invalid type", "wrong kind of value"),
        ("unit variant", "name"),
        ("variant", "choice"),
        ("Option<", "optional <"),
        ("Vec<", "array <"),
    ] {
        out = out.replace(rust, words);
    }
    for kw in ["struct ", "enum "] {
        while let Some(i) = out.find(kw) {
            let end = out[i + kw.len()..]
                .find(|c: char| !c.is_alphanumeric() && c != '_')
                .map_or(out.len(), |j| i + kw.len() + j);
            out.replace_range(i..end, "a value of this field's kind");
        }
    }
    out
}

/// The dotted path of a key given twice: its table's header (the last `[table]` or
/// `[[array]]` line above it, counted) and the key. The document does not parse, so the path
/// is read from the lines.
fn duplicate_key_path(text: &str, span: std::ops::Range<usize>) -> Option<String> {
    let key = text.get(span.clone())?.trim().trim_matches('"').to_string();
    let before = &text[..span.start.min(text.len())];
    let mut header: Option<String> = None;
    let mut counts: std::collections::HashMap<String, usize> = Default::default();
    for line in before.lines() {
        let l = line.trim();
        if let Some(h) = l.strip_prefix("[[").and_then(|r| r.split("]]").next()) {
            let h = h.trim().to_string();
            let n = counts.entry(h.clone()).or_insert(0);
            header = Some(format!("{h}[{n}]"));
            *n += 1;
        } else if let Some(h) = l.strip_prefix('[').and_then(|r| r.split(']').next()) {
            header = Some(h.trim().to_string());
        }
    }
    // a header given twice: the span is the header's own key
    let line = text[..span.start].rsplit('\n').next().unwrap_or("");
    if line.trim_start().starts_with('[') {
        return Some(
            line.trim()
                .trim_matches(|c| c == '[' || c == ']')
                .trim()
                .to_string(),
        );
    }
    Some(match header {
        Some(h) => format!("{h}.{key}"),
        None => key,
    })
}

/// 1-based line and column of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// The first backticked word of a serde message (`missing field `name``).
fn backticked(msg: &str) -> Option<String> {
    let start = msg.find('`')? + 1;
    let len = msg[start..].find('`')?;
    Some(msg[start..start + len].to_string())
}

/// Dotted path of the innermost key or value that contains a byte offset.
fn path_at(text: &str, offset: usize) -> Option<String> {
    use toml::de::{DeTable, DeValue};
    fn walk(v: &DeValue<'_>, offset: usize, path: &mut String) {
        match v {
            DeValue::Table(t) => {
                for (k, val) in t.iter() {
                    let in_key = k.span().contains(&offset);
                    if in_key
                        || val.span().contains(&offset)
                        || matches!(val.get_ref(), DeValue::Table(_) | DeValue::Array(_))
                            && contains_deep(val.get_ref(), offset)
                    {
                        if !path.is_empty() {
                            path.push('.');
                        }
                        path.push_str(k.get_ref());
                        if !in_key {
                            walk(val.get_ref(), offset, path);
                        }
                        return;
                    }
                }
            }
            DeValue::Array(a) => {
                for (i, val) in a.iter().enumerate() {
                    if val.span().contains(&offset) || contains_deep(val.get_ref(), offset) {
                        path.push_str(&format!("[{i}]"));
                        walk(val.get_ref(), offset, path);
                        return;
                    }
                }
            }
            _ => {}
        }
    }
    fn contains_deep(v: &DeValue<'_>, offset: usize) -> bool {
        match v {
            DeValue::Table(t) => t.iter().any(|(k, val)| {
                k.span().contains(&offset)
                    || val.span().contains(&offset)
                    || contains_deep(val.get_ref(), offset)
            }),
            DeValue::Array(a) => a
                .iter()
                .any(|val| val.span().contains(&offset) || contains_deep(val.get_ref(), offset)),
            _ => false,
        }
    }
    let doc = DeTable::parse(text).ok()?;
    let root = DeValue::Table(doc.into_inner());
    let mut path = String::new();
    walk(&root, offset, &mut path);
    (!path.is_empty()).then_some(path)
}

/// Line and column of a dotted field path, or of its nearest ancestor present in the file.
fn locate(text: &str, field: &str) -> Option<(usize, usize)> {
    use super::path::Segment;
    use toml::de::{DeTable, DeValue};
    let doc = DeTable::parse(text).ok()?;
    let segs = super::FieldPath::parse(field).ok()?.0;
    let mut best: Option<usize> = None;
    let mut cur = DeValue::Table(doc.into_inner());
    for seg in segs {
        let next = match (&cur, seg) {
            (DeValue::Table(t), Segment::Key(k)) => t
                .iter()
                .find(|(kk, _)| kk.get_ref() == &k)
                .map(|(kk, v)| (kk.span().start, v.clone())),
            (DeValue::Array(a), Segment::Index(i)) => a.get(i).map(|v| (v.span().start, v.clone())),
            _ => None,
        };
        match next {
            Some((start, v)) => {
                best = Some(start);
                cur = v.into_inner();
            }
            None => break,
        }
    }
    best.map(|o| line_col(text, o))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{
        Axis, ObstacleMethod, PlantKind, PushBody, QpBackend, Reference, SolverMode,
    };

    /// The names serde takes for an enum, read from its own message for a wrong one.
    fn names<T: serde::de::DeserializeOwned>() -> Vec<String> {
        let e = toml::from_str::<std::collections::HashMap<String, T>>("v = \"?\"")
            .err()
            .expect("`?` is no variant");
        e.message()
            .split('`')
            .skip(3)
            .step_by(2)
            .map(str::to_string)
            .collect()
    }

    #[test]
    fn enum_words_list_every_name_the_schema_takes() {
        let words = |k: &str| ENUM_FIELDS.iter().find(|(f, _)| *f == k).unwrap().1;
        for (field, names) in [
            ("mode", names::<SolverMode>()),
            ("qp", names::<QpBackend>()),
            ("obstacle_method", names::<ObstacleMethod>()),
            ("plant", names::<PlantKind>()),
            ("reference", names::<Reference>()),
            ("body", names::<PushBody>()),
            ("normal", names::<Axis>()),
        ] {
            assert!(!names.is_empty(), "{field}");
            for n in names {
                assert!(words(field).contains(&format!("`{n}`")), "{field}: {n}");
            }
        }
    }
}
