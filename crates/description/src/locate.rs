//! Finds the line of a field path (`links.foo.joint.limits`, `soles[1].body`) in YAML text.
//!
//! serde_yaml reports locations only for values it fails to deserialize; checks made after
//! deserialization (unknown parents, negative masses) need this to point at a line. It reads
//! the block layout only: a key written inside a flow mapping is searched on the line of its
//! enclosing key, and when a segment cannot be found the innermost one found is returned.

use aplomb_model::SourceSpan;

enum Segment<'a> {
    Key(&'a str),
    Index(usize),
}

fn segments(path: &str) -> Vec<Segment<'_>> {
    let mut out = Vec::new();
    for part in path.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if !key.is_empty() {
            out.push(Segment::Key(key));
        }
        while let Some(tail) = rest.strip_prefix('[') {
            let Some((index, after)) = tail.split_once(']') else { break };
            if let Ok(i) = index.parse() {
                out.push(Segment::Index(i));
            }
            rest = after;
        }
    }
    out
}

struct Line<'a> {
    number: usize,
    indent: usize,
    text: &'a str,
}

/// The 1-based line and column of `path` in `text`, or of its innermost segment found.
pub(crate) fn locate(text: &str, path: &str) -> Option<SourceSpan> {
    let lines: Vec<Line> = text
        .lines()
        .enumerate()
        .filter_map(|(n, raw)| {
            let trimmed = raw.trim_start();
            (!trimmed.is_empty() && !trimmed.starts_with('#')).then(|| Line {
                number: n + 1,
                indent: raw.len() - trimmed.len(),
                text: raw,
            })
        })
        .collect();
    let mut found: Option<SourceSpan> = None;
    // the block being searched: lines after `start` indented deeper than `parent_indent`
    let mut start = 0usize;
    let mut parent_indent: isize = -1;
    // after an index: the item line, whose text after "- " may hold the first key
    let mut item: Option<(usize, usize)> = None;
    // inside a flow collection on one line: (line index, column to search from)
    let mut flow: Option<(usize, usize)> = None;
    for segment in segments(path) {
        if let Some((li, col)) = flow {
            if let Segment::Key(key) = segment {
                let t = lines[li].text;
                if let Some(pos) = find_key(&t[col.min(t.len())..], key) {
                    let c = col + pos;
                    found = Some(SourceSpan { line: lines[li].number, column: c + 1 });
                    flow = Some((li, c + key.len()));
                    continue;
                }
            }
            return found;
        }
        let block: Vec<usize> =
            (start..lines.len()).take_while(|&i| lines[i].indent as isize > parent_indent).collect();
        let block_indent = block.first().map(|&i| lines[i].indent);
        match segment {
            Segment::Key(key) => {
                if let Some((li, key_indent)) = item.take() {
                    if key_at(&lines[li].text[key_indent..], key) {
                        found = Some(SourceSpan { line: lines[li].number, column: key_indent + 1 });
                        start = li + 1;
                        parent_indent = key_indent as isize;
                        continue;
                    }
                }
                let hit = block
                    .iter()
                    .copied()
                    .find(|&i| Some(lines[i].indent) == block_indent && key_at(&lines[i].text[lines[i].indent..], key));
                match hit {
                    Some(i) => {
                        found = Some(SourceSpan { line: lines[i].number, column: lines[i].indent + 1 });
                        start = i + 1;
                        parent_indent = lines[i].indent as isize;
                        // a value on the same line (`key: {…}` or `key: [...]`) is a flow value
                        let after =
                            lines[i].text[lines[i].indent..].split_once(':').map(|(_, v)| v.trim()).unwrap_or("");
                        if after.starts_with('{') || after.starts_with('[') {
                            flow = Some((i, lines[i].indent + key.len()));
                        }
                    }
                    None => {
                        // the parent's value may be a flow mapping on the parent line
                        if let (Some(span), true) = (&found, start > 0) {
                            let li = start - 1;
                            let t = lines[li].text;
                            if let Some(pos) = find_key(t, key) {
                                found = Some(SourceSpan { line: span.line, column: pos + 1 });
                                flow = Some((li, pos + key.len()));
                                continue;
                            }
                        }
                        return found;
                    }
                }
            }
            Segment::Index(n) => {
                let items: Vec<usize> = block
                    .iter()
                    .copied()
                    .filter(|&i| {
                        Some(lines[i].indent) == block_indent && lines[i].text[lines[i].indent..].starts_with('-')
                    })
                    .collect();
                match items.get(n) {
                    Some(&i) => {
                        let l = &lines[i];
                        found = Some(SourceSpan { line: l.number, column: l.indent + 1 });
                        let rest = &l.text[l.indent + 1..];
                        let key_indent = l.indent + 1 + (rest.len() - rest.trim_start().len());
                        if rest.trim_start().starts_with('{') {
                            flow = Some((i, key_indent));
                        } else {
                            item = Some((i, key_indent));
                        }
                        start = i + 1;
                        parent_indent = l.indent as isize;
                    }
                    None => return found,
                }
            }
        }
    }
    found
}

/// `text` starts with `key:` (optionally quoted).
pub(crate) fn key_at(text: &str, key: &str) -> bool {
    for quote in ["", "\"", "'"] {
        if let Some(rest) =
            text.strip_prefix(quote).and_then(|t| t.strip_prefix(key)).and_then(|t| t.strip_prefix(quote))
        {
            if rest.trim_start().starts_with(':') {
                return true;
            }
        }
    }
    false
}

/// Byte offset of `key:` in `text` at a word boundary.
fn find_key(text: &str, key: &str) -> Option<usize> {
    let mut from = 0;
    while let Some(pos) = text[from..].find(key) {
        let at = from + pos;
        let before_ok = at == 0 || !text.as_bytes()[at - 1].is_ascii_alphanumeric() && text.as_bytes()[at - 1] != b'_';
        if before_ok && key_at(&text[at..], key) {
            return Some(at);
        }
        from = at + key.len().max(1);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "name: x\nlinks:\n  base:\n    inertial: {mass: 1}\n  foo:\n    parent: base\n    inertial:\n      mass: -1\nsoles:\n  - body: foo\n    z: 0\n  - {body: bar, z: 1}\n";

    fn at(path: &str) -> (usize, usize) {
        let s = locate(TEXT, path).unwrap();
        (s.line, s.column)
    }

    #[test]
    fn block_keys_items_and_flow_keys_are_found() {
        assert_eq!(at("links.foo.inertial.mass"), (8, 7));
        assert_eq!(at("links.foo.parent"), (6, 5));
        assert_eq!(at("links.base.inertial.mass"), (4, 16));
        assert_eq!(at("soles[0].body"), (10, 5));
        assert_eq!(at("soles[0].z"), (11, 5));
        assert_eq!(at("soles[1].body"), (12, 6));
        // missing leaf: the innermost key found
        assert_eq!(at("links.foo.joint.limits"), (5, 3));
        assert!(locate(TEXT, "nothing").is_none());
    }
}
