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
    let field = e
        .span()
        .and_then(|s| path_at(text, s.start))
        .or_else(|| backticked(e.message()))
        .unwrap_or_else(|| "<file>".into());
    WorldError {
        file: file.into(),
        line,
        column,
        field,
        message: user_message(e.message()),
    }
}

/// A serde message in the user's words: no Rust type names.
pub fn user_message(m: &str) -> String {
    if m.contains("UDesSpec") {
        return "must be \"hover\", \"paper\" or five numbers [f, M_x, M_y, M_z, tau]".into();
    }
    if m.contains("untagged enum") {
        return "has a value of a form this field does not take".into();
    }
    // serde names Rust types; say what a person would write
    let mut out = m.to_string();
    for (rust, words) in [
        ("expected f64", "expected a number"),
        ("expected usize", "expected a whole number, 0 or more"),
        ("expected u64", "expected a whole number, 0 or more"),
        ("expected u32", "expected a whole number, 0 or more"),
        ("expected i64", "expected a whole number"),
        ("expected a sequence", "expected an array"),
        ("floating point", "number"),
        ("invalid type: map", "invalid type: a table"),
        ("invalid type: sequence", "invalid type: an array"),
    ] {
        out = out.replace(rust, words);
    }
    out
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
    use toml::de::{DeTable, DeValue};
    let doc = DeTable::parse(text).ok()?;
    let mut segs: Vec<Seg> = Vec::new();
    for part in field.split('.') {
        let (name, rest) = part.split_once('[').map_or((part, ""), |(n, r)| (n, r));
        segs.push(Seg::Key(name.to_string()));
        for idx in rest.split('[') {
            if let Ok(i) = idx.trim_end_matches(']').parse::<usize>() {
                segs.push(Seg::Index(i));
            }
        }
    }
    let mut best: Option<usize> = None;
    let mut cur = DeValue::Table(doc.into_inner());
    for seg in segs {
        let next = match (&cur, seg) {
            (DeValue::Table(t), Seg::Key(k)) => t
                .iter()
                .find(|(kk, _)| kk.get_ref() == &k)
                .map(|(kk, v)| (kk.span().start, v.clone())),
            (DeValue::Array(a), Seg::Index(i)) => a.get(i).map(|v| (v.span().start, v.clone())),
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

enum Seg {
    Key(String),
    Index(usize),
}
