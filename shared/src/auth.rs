//! The command token of the network daemons (the gateway's HTTP API, the shore bridge's
//! operator queryable): loaded once at start-up from `gateway.token_file` (refused if group- or
//! other-readable) or `ASV_GATEWAY_TOKEN`, and compared in constant time.

use std::os::unix::fs::PermissionsExt;
use std::path::Path;

/// The token file is unusable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("token file {path}: {reason}")]
pub struct TokenError {
    pub path: String,
    pub reason: String,
}

/// Environment variable holding the token when no token file is configured.
pub const TOKEN_ENV: &str = "ASV_GATEWAY_TOKEN";
/// Longest token file read (bytes).
const MAX_TOKEN_FILE_BYTES: u64 = 4096;

/// A bearer token.
#[derive(Clone)]
pub struct Token(Vec<u8>);

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(..)")
    }
}

impl Token {
    /// A token of `text` (surrounding whitespace removed); `None` when that leaves nothing.
    pub fn new(text: &str) -> Option<Self> {
        let t = text.trim();
        (!t.is_empty()).then(|| Self(t.as_bytes().to_vec()))
    }

    /// The token's bytes, for a client that sends it (the shore tool).
    pub fn expose(&self) -> &[u8] {
        &self.0
    }

    /// Whether `offered` is the token, in time independent of where they differ.
    pub fn matches(&self, offered: &[u8]) -> bool {
        constant_time_eq(&self.0, offered)
    }

    /// The token of the configuration: the file when configured, else the environment.
    pub fn load(token_file: Option<&str>) -> Result<Option<Self>, TokenError> {
        match token_file {
            Some(path) => Self::from_file(Path::new(path)).map(Some),
            None => Ok(std::env::var(TOKEN_ENV).ok().and_then(|t| Self::new(&t))),
        }
    }

    fn from_file(path: &Path) -> Result<Self, TokenError> {
        let err = |reason: String| TokenError {
            path: path.display().to_string(),
            reason,
        };
        let meta = std::fs::metadata(path).map_err(|e| err(e.to_string()))?;
        let mode = meta.permissions().mode();
        if mode & 0o077 != 0 {
            return Err(err(format!(
                "mode {:o} lets group or others read it (chmod 600)",
                mode & 0o777
            )));
        }
        if meta.len() > MAX_TOKEN_FILE_BYTES {
            return Err(err(format!(
                "{} bytes (at most {MAX_TOKEN_FILE_BYTES})",
                meta.len()
            )));
        }
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        Self::new(&text).ok_or_else(|| err("empty".into()))
    }
}

/// Equality of two byte strings whose running time depends only on their lengths.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let mut diff = u8::from(a.len() != b.len());
    for (i, x) in a.iter().enumerate() {
        // Compare against `b` cyclically so that the loop length is always `a.len()`.
        let y = if b.is_empty() { !*x } else { b[i % b.len()] };
        diff |= x ^ y;
    }
    diff == 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn comparison() {
        assert!(constant_time_eq(b"secret", b"secret"));
        assert!(!constant_time_eq(b"secret", b"secreT"));
        assert!(!constant_time_eq(b"secret", b"secretsecret"));
        assert!(!constant_time_eq(b"secret", b"secre"));
        assert!(!constant_time_eq(b"secret", b""));
        assert!(!constant_time_eq(b"", b"x"));
        assert!(constant_time_eq(b"", b""));
    }

    #[test]
    fn token_file_permissions() {
        let dir = std::env::temp_dir().join(format!("asv-shared-token-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("token");
        let mut f = std::fs::File::create(&path).expect("create");
        f.write_all(b"  s3cret\n").expect("write");
        drop(f);
        let p = path.to_str().expect("utf-8");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).expect("chmod");
        let e = Token::load(Some(p)).expect_err("group/other-readable");
        assert!(e.to_string().contains("chmod 600"), "{e}");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).expect("chmod");
        let t = Token::load(Some(p)).expect("loads").expect("some");
        assert!(t.matches(b"s3cret"));
        std::fs::write(&path, "\n").expect("write");
        assert!(Token::load(Some(p)).is_err());
        assert!(Token::load(Some(dir.join("none").to_str().expect("utf-8"))).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
