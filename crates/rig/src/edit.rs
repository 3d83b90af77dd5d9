//! A line-level editor of YAML robot files: sets fields of `servos:` entries and joint
//! `limits`, keeping every other byte of the file (comments, order, spacing) as it was.
//!
//! `serde_yaml` drops comments when it writes, so the calibration does not round-trip the file
//! through it. Instead it edits the lines that hold the values: a servo entry or a `joint:`
//! written as a one-line flow mapping (`{backend: dynamixel, id: 1, zero_offset: 0.1}`, the
//! style of `configs/`) has one entry of its braces replaced or appended; one written as a
//! block mapping has one line replaced or a line inserted after its last field.
//!
//! ## Limitations
//! - A flow mapping must open and close on one line; anchors, aliases and multi-document
//!   files are not edited (the edit fails with the line and the reason).
//! - Keys are compared after removing plain quotes; escapes inside quoted keys are not read.
//! - Only joints declared under the file's own `links:` get limits: a YAML file that takes its
//!   tree from a URDF or MJCF file has its servo fields edited, and the edit of a limit fails
//!   naming the joint.

use std::collections::BTreeMap;

/// Fields to set in a robot file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Edits {
    /// By joint name: fields of its `servos:` entry, as (field, YAML value text).
    pub servo_fields: BTreeMap<String, Vec<(String, String)>>,
    /// By joint name: its new `limits: [lower, upper]`, rad (m for a prismatic joint).
    pub limits: BTreeMap<String, [f64; 2]>,
}

/// Why a robot file could not be edited.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{file}:{line}: {message}")]
pub struct EditError {
    /// The file, as given for messages.
    pub file: String,
    /// One-based line (0 when the problem is not at a line).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

/// A number as written into a robot file: at most 6 decimals (1e-6 rad, a thousandth of a
/// Dynamixel encoder count), no trailing zeros, never `-0`.
pub fn format_number(x: f64) -> String {
    let mut s = format!("{x:.6}");
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    if s == "-0" {
        s = "0".into();
    }
    s
}

/// `[lower, upper]` as written into a robot file.
pub fn format_limits(limits: [f64; 2]) -> String {
    format!("[{}, {}]", format_number(limits[0]), format_number(limits[1]))
}

/// Applies `edits` to the text of a YAML robot file; `file` names it in errors. Lines that no
/// edit touches are returned byte for byte.
pub fn edit_robot_text(text: &str, file: &str, edits: &Edits) -> Result<String, EditError> {
    let mut lines: Vec<String> = text.split_inclusive('\n').map(str::to_string).collect();
    let err = |line: usize, message: String| EditError { file: file.to_string(), line, message };

    for (joint, fields) in &edits.servo_fields {
        let at = find_servo(&lines, joint).ok_or_else(|| err(0, format!("no `servos.{joint}` entry to edit")))?;
        for (field, value) in fields {
            set_field(&mut lines, at, field, value)
                .map_err(|(line, m)| err(line + 1, format!("servos.{joint}: {m}")))?;
        }
    }
    for (joint, limits) in &edits.limits {
        let at = find_joint(&lines, joint)
            .ok_or_else(|| err(0, format!("no `joint:` with `name: {joint}` under `links:` to edit")))?;
        set_field(&mut lines, at, "limits", &format_limits(*limits))
            .map_err(|(line, m)| err(line + 1, format!("joint `{joint}`: {m}")))?;
    }
    Ok(lines.concat())
}

/// Leading spaces of a line.
fn indent(line: &str) -> usize {
    line.len() - line.trim_start_matches(' ').len()
}

/// A blank line or a comment line.
fn is_filler(line: &str) -> bool {
    let t = line.trim();
    t.is_empty() || t.starts_with('#')
}

/// The key of a `key: value` (or `key:`) line and the byte offset of its value.
fn key_of(line: &str) -> Option<(String, usize)> {
    if is_filler(line) {
        return None;
    }
    let start = indent(line);
    let body = &line[start..];
    let (key, after) = if let Some(q @ ('"' | '\'')) = body.chars().next() {
        let end = body[1..].find(q)? + 1;
        (body[1..end].to_string(), end + 1)
    } else {
        let colon = find_mapping_colon(body)?;
        (body[..colon].trim_end().to_string(), colon)
    };
    let rest = &body[after..];
    let rest = rest.strip_prefix(':')?;
    if !(rest.is_empty() || rest.starts_with([' ', '\n', '\r'])) {
        return None;
    }
    Some((key, start + after + 1))
}

/// The first `:` followed by a space or the end of the line, outside brackets.
fn find_mapping_colon(s: &str) -> Option<usize> {
    let bytes = s.as_bytes();
    for (k, &b) in bytes.iter().enumerate() {
        match b {
            b':' if matches!(bytes.get(k + 1), None | Some(b' ' | b'\n' | b'\r')) => return Some(k),
            b'#' if k > 0 && bytes[k - 1] == b' ' => return None,
            b'{' | b'[' => return None,
            _ => {}
        }
    }
    None
}

/// The value text of a key line (after the colon), without its trailing comment and spaces.
fn value_text(line: &str, at: usize) -> &str {
    let rest = &line[at..];
    let end = comment_start(rest).unwrap_or(rest.len());
    rest[..end].trim()
}

/// Where a ` #` comment starts, outside quotes.
fn comment_start(s: &str) -> Option<usize> {
    let mut quote = None;
    let bytes = s.as_bytes();
    for (k, &b) in bytes.iter().enumerate() {
        match (quote, b) {
            (None, b'"' | b'\'') => quote = Some(b),
            (Some(q), _) if b == q => quote = None,
            (None, b'#') if k == 0 || bytes[k - 1] == b' ' => return Some(k),
            _ => {}
        }
    }
    None
}

/// The lines `[start + 1, end)` that belong to the block value of the key line `start`.
fn block_end(lines: &[String], start: usize) -> usize {
    let own = indent(&lines[start]);
    let mut end = start + 1;
    let mut k = start + 1;
    while k < lines.len() {
        if is_filler(&lines[k]) {
            k += 1;
            continue;
        }
        if indent(&lines[k]) <= own {
            break;
        }
        k += 1;
        end = k;
    }
    end
}

/// The line range of a top-level section `name:`.
fn section(lines: &[String], name: &str) -> Option<(usize, usize)> {
    let start = lines.iter().position(|l| indent(l) == 0 && key_of(l).is_some_and(|(k, _)| k == name))?;
    Some((start, block_end(lines, start)))
}

/// The line of `servos.<joint>`.
fn find_servo(lines: &[String], joint: &str) -> Option<usize> {
    let (start, end) = section(lines, "servos")?;
    let entry_indent = (start + 1..end).find(|&k| !is_filler(&lines[k])).map(|k| indent(&lines[k]))?;
    (start + 1..end)
        .find(|&k| indent(&lines[k]) == entry_indent && key_of(&lines[k]).is_some_and(|(key, _)| key == joint))
}

/// The `joint:` line under `links:` whose `name` is `joint`.
fn find_joint(lines: &[String], joint: &str) -> Option<usize> {
    let (start, end) = section(lines, "links")?;
    (start + 1..end).find(|&k| {
        let Some((key, at)) = key_of(&lines[k]) else { return false };
        if key != "joint" {
            return false;
        }
        let value = value_text(&lines[k], at);
        let name = if value.starts_with('{') {
            flow_entries(value).ok().and_then(|entries| {
                entries.iter().find(|(key, _, _)| unquote(key) == "name").map(|(_, v, _)| unquote(v).to_string())
            })
        } else {
            let end = block_end(lines, k);
            (k + 1..end).find_map(|c| {
                let (key, at) = key_of(&lines[c])?;
                (key == "name").then(|| unquote(value_text(&lines[c], at)).to_string())
            })
        };
        name.as_deref() == Some(joint)
    })
}

fn unquote(s: &str) -> &str {
    let s = s.trim();
    for q in ['"', '\''] {
        if let Some(inner) = s.strip_prefix(q).and_then(|r| r.strip_suffix(q)) {
            return inner;
        }
    }
    s
}

/// The top-level entries of a one-line flow mapping `{k: v, …}`: (key, value, byte range of
/// the value in `flow`).
fn flow_entries(flow: &str) -> Result<Vec<(String, String, std::ops::Range<usize>)>, String> {
    let inner_start = 1;
    let Some(close) = matching_close(flow) else {
        return Err("a flow mapping that does not close on its line".into());
    };
    let mut entries = Vec::new();
    let mut depth = 0i32;
    let mut quote = None;
    let mut piece_start = inner_start;
    let bytes = flow.as_bytes();
    let mut push = |from: usize, to: usize| -> Result<(), String> {
        let piece = &flow[from..to];
        if piece.trim().is_empty() {
            return Ok(());
        }
        let colon = piece.find(": ").or_else(|| piece.trim_end().ends_with(':').then(|| piece.rfind(':').unwrap()));
        let Some(colon) = colon else {
            return Err(format!("an entry without `key: value` in the flow mapping: `{}`", piece.trim()));
        };
        let value_from = from + colon + 1;
        let lead = flow[value_from..to].len() - flow[value_from..to].trim_start().len();
        let trail = flow[value_from..to].len() - flow[value_from..to].trim_end().len();
        entries.push((
            piece[..colon].trim().to_string(),
            flow[value_from..to].trim().to_string(),
            value_from + lead..to - trail,
        ));
        Ok(())
    };
    for (k, &b) in bytes.iter().enumerate().take(close).skip(inner_start) {
        match (quote, b) {
            (None, b'"' | b'\'') => quote = Some(b),
            (Some(q), _) if b == q => quote = None,
            (None, b'{' | b'[') => depth += 1,
            (None, b'}' | b']') => depth -= 1,
            (None, b',') if depth == 0 => {
                push(piece_start, k)?;
                piece_start = k + 1;
            }
            _ => {}
        }
    }
    push(piece_start, close)?;
    Ok(entries)
}

/// The index of the `}` closing the `{` at 0.
fn matching_close(flow: &str) -> Option<usize> {
    let mut depth = 0;
    let mut quote = None;
    for (k, b) in flow.bytes().enumerate() {
        match (quote, b) {
            (None, b'"' | b'\'') => quote = Some(b),
            (Some(q), _) if b == q => quote = None,
            (None, b'{' | b'[') => depth += 1,
            (None, b'}' | b']') => {
                depth -= 1;
                if depth == 0 {
                    return Some(k);
                }
            }
            _ => {}
        }
    }
    None
}

/// Sets `field: value` in the mapping of key line `at` (flow on the line, or block below it).
/// On failure: the zero-based line and the reason.
fn set_field(lines: &mut Vec<String>, at: usize, field: &str, value: &str) -> Result<(), (usize, String)> {
    let (_, value_at) = key_of(&lines[at]).ok_or((at, "not a `key:` line".to_string()))?;
    let line = lines[at].clone();
    let rest = &line[value_at..];
    let lead = rest.len() - rest.trim_start().len();
    let flow_at = value_at + lead;
    let value_now = value_text(&line, value_at);
    if value_now.starts_with('{') {
        let flow = &line[flow_at..];
        let close = matching_close(flow).ok_or((at, "a flow mapping that does not close on its line".to_string()))?;
        let entries = flow_entries(flow).map_err(|m| (at, m))?;
        let new_line = match entries.iter().find(|(key, _, _)| unquote(key) == field) {
            Some((_, _, range)) => {
                format!("{}{}{}", &line[..flow_at + range.start], value, &line[flow_at + range.end..])
            }
            None => {
                let sep = if entries.is_empty() { "" } else { ", " };
                let before = line[..flow_at + close].trim_end_matches(' ');
                format!("{before}{sep}{field}: {value}{}", &line[flow_at + close..])
            }
        };
        lines[at] = new_line;
        return Ok(());
    }
    if !value_now.is_empty() {
        return Err((
            at,
            format!("expected a mapping (flow `{{…}}` or block) to set `{field}` in, found `{value_now}`"),
        ));
    }
    let end = block_end(lines, at);
    let children: Vec<usize> = (at + 1..end).filter(|&k| !is_filler(&lines[k])).collect();
    let child_indent = children.first().map(|&k| indent(&lines[k])).unwrap_or(indent(&line) + 2);
    for &k in &children {
        if indent(&lines[k]) != child_indent {
            continue;
        }
        if let Some((key, vat)) = key_of(&lines[k]) {
            if key == field {
                let old = lines[k].clone();
                let rest = &old[vat..];
                let comment = comment_start(rest).map(|c| rest[c..].trim_end_matches(['\n', '\r'])).unwrap_or("");
                let ending = &old[old.trim_end_matches(['\n', '\r']).len()..];
                let ending = if ending.is_empty() { "\n" } else { ending };
                let comment = if comment.is_empty() { String::new() } else { format!(" {comment}") };
                lines[k] = format!("{}{field}: {value}{comment}{ending}", &old[..child_indent]);
                return Ok(());
            }
        }
    }
    let after = children.last().copied().unwrap_or(at);
    if !lines[after].ends_with('\n') {
        lines[after].push('\n');
    }
    lines.insert(after + 1, format!("{}{field}: {value}\n", " ".repeat(child_indent)));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "\
# a two-joint arm
name: arm   # the name
links:
  base: {}
  upper:
    parent: base
    # the shoulder
    joint: {name: shoulder, type: revolute, axis: [0, 1, 0], limits: [-1.5, 1.5]}  # keep me
    inertial: {mass: 0.2, com: [0.05, 0, 0]}
  fore:
    parent: upper
    joint:
      name: elbow
      type: revolute
      axis: [0, 1, 0]
    inertial: {mass: 0.1, com: [0.05, 0, 0]}
servos:
  shoulder: {backend: dynamixel, bus: arm, id: 1, model: XL330-M288}  # horn at 3 o'clock
  elbow:
    backend: dynamixel
    bus: arm
    id: 2
    zero_offset: 0.5   # old
# trailing comment
";

    fn edits() -> Edits {
        let mut e = Edits::default();
        e.servo_fields.insert("shoulder".into(), vec![("zero_offset".into(), format_number(0.25))]);
        e.servo_fields.insert("elbow".into(), vec![("zero_offset".into(), format_number(-0.125))]);
        e.limits.insert("shoulder".into(), [-1.0, 1.25]);
        e.limits.insert("elbow".into(), [0.0, 2.0]);
        e
    }

    #[test]
    fn flow_and_block_entries_are_set_and_every_other_line_is_untouched() {
        let out = edit_robot_text(FILE, "arm.yaml", &edits()).unwrap();
        let before: Vec<&str> = FILE.lines().collect();
        let after: Vec<&str> = out.lines().collect();
        assert_eq!(after.len(), before.len() + 1, "one line inserted (the elbow's limits)\n{out}");
        assert_eq!(
            after[7],
            "    joint: {name: shoulder, type: revolute, axis: [0, 1, 0], limits: [-1, 1.25]}  # keep me"
        );
        assert_eq!(after[15], "      limits: [0, 2]");
        assert_eq!(after[18], "  shoulder: {backend: dynamixel, bus: arm, id: 1, model: XL330-M288, zero_offset: 0.25}  # horn at 3 o'clock");
        assert_eq!(after[23], "    zero_offset: -0.125 # old");
        let changed = [7usize, 17, 22];
        for (k, line) in before.iter().enumerate() {
            let k_after = if k >= 15 { k + 1 } else { k };
            if !changed.contains(&k) {
                assert_eq!(after[k_after], *line, "line {} changed", k + 1);
            }
        }
    }

    #[test]
    fn editing_twice_gives_the_same_file() {
        let once = edit_robot_text(FILE, "arm.yaml", &edits()).unwrap();
        let twice = edit_robot_text(&once, "arm.yaml", &edits()).unwrap();
        assert_eq!(once, twice);
    }

    #[test]
    fn an_empty_edit_is_the_identity_byte_for_byte() {
        let crlf = FILE.replace('\n', "\r\n");
        assert_eq!(edit_robot_text(&crlf, "arm.yaml", &Edits::default()).unwrap(), crlf);
    }

    #[test]
    fn a_missing_servo_or_joint_is_named() {
        let mut e = Edits::default();
        e.servo_fields.insert("wrist".into(), vec![("zero_offset".into(), "0".into())]);
        let err = edit_robot_text(FILE, "arm.yaml", &e).unwrap_err();
        assert_eq!(err.to_string(), "arm.yaml:0: no `servos.wrist` entry to edit");
        let mut e = Edits::default();
        e.limits.insert("wrist".into(), [0.0, 1.0]);
        assert!(edit_robot_text(FILE, "arm.yaml", &e).unwrap_err().message.contains("name: wrist"));
    }

    #[test]
    fn numbers_are_short_and_never_negative_zero() {
        assert_eq!(format_number(-0.0000001), "0");
        assert_eq!(format_number(1.0), "1");
        assert_eq!(format_number(0.0015339807878856412), "0.001534");
        assert_eq!(format_limits([-1.5, 2.25]), "[-1.5, 2.25]");
    }
}
