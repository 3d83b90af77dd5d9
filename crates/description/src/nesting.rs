//! A guard run on every YAML text before it is parsed (robot files, scenarios, pose sets,
//! constraint and task files): too large or too deeply nested a document is refused at once,
//! with the line it goes too deep at. A YAML parser given 200 KB of nested brackets works for
//! tens of seconds and recursion could exhaust the stack; no real file of aplomb's nests more
//! than a dozen levels.

use aplomb_model::SourceSpan;

use crate::error::{DescriptionError, ErrorKind};

/// The deepest nesting a YAML document may have: flow collections (`[`, `{`) and block
/// levels (indentation) together.
pub const MAX_YAML_DEPTH: usize = 64;

/// The largest YAML document, bytes (16 MiB).
pub const MAX_YAML_BYTES: usize = 16 << 20;

/// Refuses `text` (named `file` in the error) when it is larger than [`MAX_YAML_BYTES`] or
/// nests deeper than [`MAX_YAML_DEPTH`]. Linear in the size of the text, allocation-free but
/// for the indentation stack.
pub fn check_yaml_nesting(text: &str, file: &str) -> Result<(), DescriptionError> {
    if text.len() > MAX_YAML_BYTES {
        return Err(DescriptionError::new(
            ErrorKind::Invalid,
            file,
            None,
            "",
            format!("expected a YAML document of at most {MAX_YAML_BYTES} bytes, found {}", text.len()),
        ));
    }
    let too_deep = |line: usize, column: usize| {
        Err(DescriptionError::new(
            ErrorKind::Invalid,
            file,
            Some(SourceSpan { line, column }),
            "",
            format!("expected YAML nested at most {MAX_YAML_DEPTH} levels deep, found deeper"),
        ))
    };
    // block levels: the indentations of the enclosing lines
    let mut indents: Vec<usize> = Vec::new();
    let mut flow = 0usize;
    for (n, line) in text.lines().enumerate() {
        let body = line.trim_start_matches(' ');
        if flow == 0 && !body.is_empty() && !body.starts_with('#') {
            let indent = line.len() - body.len();
            while indents.last().is_some_and(|&i| i >= indent) {
                indents.pop();
            }
            indents.push(indent);
            // a `- ` item opens one more level on the same line
            let items = body.split("- ").take_while(|p| p.is_empty()).count() + body.starts_with("- ") as usize;
            if indents.len() + items > MAX_YAML_DEPTH {
                return too_deep(n + 1, indent + 1);
            }
        }
        let mut quote: Option<char> = None;
        for (c, ch) in body.char_indices() {
            match (quote, ch) {
                (Some(q), ch) if ch == q => quote = None,
                (Some(_), _) => {}
                (None, '"' | '\'') => quote = Some(ch),
                (None, '#') if c == 0 || body[..c].ends_with(' ') => break,
                (None, '[' | '{') => {
                    flow += 1;
                    if flow + indents.len() > MAX_YAML_DEPTH {
                        return too_deep(n + 1, line.len() - body.len() + c + 1);
                    }
                }
                (None, ']' | '}') => flow = flow.saturating_sub(1),
                _ => {}
            }
        }
    }
    Ok(())
}

/// The path (`tasks[2].target[0]`) of the first number of `value` that is not finite (NaN,
/// ±∞, `.nan`, `.inf`), if any: for files whose every number must be a measurement.
pub fn first_non_finite(value: &serde_yaml::Value) -> Option<String> {
    fn walk(value: &serde_yaml::Value, path: &mut String) -> bool {
        match value {
            serde_yaml::Value::Number(n) => n.as_f64().is_some_and(|x| !x.is_finite()),
            serde_yaml::Value::Sequence(items) => items.iter().enumerate().any(|(k, v)| {
                let len = path.len();
                path.push_str(&format!("[{k}]"));
                let found = walk(v, path);
                if !found {
                    path.truncate(len);
                }
                found
            }),
            serde_yaml::Value::Mapping(map) => map.iter().any(|(k, v)| {
                let len = path.len();
                let key = k.as_str().map_or_else(|| format!("{k:?}"), str::to_owned);
                if !path.is_empty() {
                    path.push('.');
                }
                path.push_str(&key);
                let found = walk(v, path);
                if !found {
                    path.truncate(len);
                }
                found
            }),
            serde_yaml::Value::Tagged(t) => walk(&t.value, path),
            _ => false,
        }
    }
    let mut path = String::new();
    walk(value, &mut path).then_some(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nested_brackets_are_refused_at_once_and_real_files_pass() {
        let deep = format!("a: {}{}\n", "[".repeat(100_000), "]".repeat(100_000));
        let started = std::time::Instant::now();
        let e = check_yaml_nesting(&deep, "deep.yaml").unwrap_err().to_string();
        assert!(started.elapsed().as_secs_f64() < 0.5);
        assert!(e.contains("deep.yaml:1:") && e.contains("nested at most 64"), "{e}");
        let blocks: String = (0..100).map(|d| format!("{}k{d}:\n", "  ".repeat(d))).collect();
        assert!(check_yaml_nesting(&blocks, "blocks.yaml").unwrap_err().to_string().contains("blocks.yaml:65:"));
        // brackets inside quotes and comments are text
        assert!(check_yaml_nesting(&format!("a: '{}'  # {}\n", "[".repeat(500), "{".repeat(500)), "q.yaml").is_ok());
        for file in ["op3.yaml", "human.yaml", "so_arm100.yaml", "bird.yaml", "fern.yaml"] {
            let path = format!("{}/../../configs/{file}", env!("CARGO_MANIFEST_DIR"));
            check_yaml_nesting(&std::fs::read_to_string(&path).unwrap(), file).unwrap();
        }
    }
}
