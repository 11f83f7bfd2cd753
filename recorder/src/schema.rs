//! Reading logs written by older versions. A message's schema only ever grows at its end (new
//! fields are appended, constants may be added anywhere), and every log carries the schema it
//! was written with. [`layout`] compares a log's schema with this version's: the same fields,
//! or a prefix of them (an older log: the missing fields keep their defaults, see
//! [`crate::cdr::CdrReader::with_fields`]), or more (a newer log: the extra trailing fields are
//! not read). Anything else cannot be decoded and is named.

/// The top-level fields of a ros2msg schema text, as `(type, name)`: its first message
/// definition, without comments, blank lines and constants (`TYPE NAME=VALUE`).
pub fn fields(text: &str) -> impl Iterator<Item = (&str, &str)> {
    text.lines()
        .take_while(|line| !line.starts_with("=="))
        .filter_map(|line| {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() || line.contains('=') {
                return None;
            }
            let mut words = line.split_whitespace();
            Some((words.next()?, words.next().unwrap_or("")))
        })
}

/// How to read payloads written with the schema `log` as this version's schema `ours`:
/// `Ok(None)` all of our fields are there, `Ok(Some(n))` only our first `n` are.
pub fn layout(log: &str, ours: &str) -> Result<Option<usize>, String> {
    // A log without its schema text (allowed by MCAP) is read as this version's.
    if log == ours || log.is_empty() {
        return Ok(None);
    }
    let mut theirs = fields(log);
    let mut n = 0;
    for (ty, name) in fields(ours) {
        match theirs.next() {
            None if n == 0 => return Err("the log's schema has no fields".into()),
            None => return Ok(Some(n)),
            Some(field) if field == (ty, name) => n += 1,
            Some((log_ty, log_name)) => {
                return Err(format!(
                    "its field {} is `{log_ty} {log_name}` where this version has `{ty} {name}`",
                    n + 1
                ));
            }
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    const OURS: &str = "# a message\nuint32 KIND_A=1\nbuiltin_interfaces/Time stamp  # when\nuint64 seq\nfloat64[3] tau\nuint64 added  # new\n";

    #[test]
    fn fields_skip_comments_constants_and_nested_definitions() {
        let text = format!("{OURS}================\nMSG: other/Thing\nuint8 hidden\n");
        let got: Vec<_> = fields(&text).collect();
        assert_eq!(
            got,
            [
                ("builtin_interfaces/Time", "stamp"),
                ("uint64", "seq"),
                ("float64[3]", "tau"),
                ("uint64", "added"),
            ]
        );
    }

    #[test]
    fn an_older_schema_is_a_prefix_and_a_newer_one_a_superset() {
        assert_eq!(layout(OURS, OURS), Ok(None));
        // Constants and comments differ, fields are the same: all of them.
        let recommented = OURS.replace("# new", "").replace("uint32 KIND_A=1\n", "");
        assert_eq!(layout(&recommented, OURS), Ok(None));
        let older = "builtin_interfaces/Time stamp\nuint64 seq\nfloat64[3] tau\n";
        assert_eq!(layout(older, OURS), Ok(Some(3)));
        let newer = format!("{OURS}uint32 later\n");
        assert_eq!(layout(&newer, OURS), Ok(None));
    }

    #[test]
    fn a_changed_field_is_named() {
        let changed = OURS.replace("float64[3] tau", "float64[6] tau");
        let err = layout(&changed, OURS).unwrap_err();
        assert!(
            err.contains("field 3") && err.contains("float64[6] tau"),
            "{err}"
        );
        assert!(layout("# nothing\n", OURS).is_err());
        assert_eq!(layout("", OURS), Ok(None), "no schema text: this version's");
    }
}
