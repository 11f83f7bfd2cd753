//! The command token (shared with the shore bridge: [`asv_shared::auth`]) and the HTTP bearer
//! header that carries it.

pub use asv_shared::auth::{TOKEN_ENV, Token, TokenError, constant_time_eq};

use crate::GatewayError;

impl From<TokenError> for GatewayError {
    fn from(e: TokenError) -> Self {
        Self::TokenFile {
            path: e.path,
            reason: e.reason,
        }
    }
}

/// The token of an `Authorization: Bearer TOKEN` header value.
pub fn bearer(header: &[u8]) -> Option<&[u8]> {
    let rest = header.strip_prefix(b"Bearer ")?;
    let start = rest.iter().position(|c| *c != b' ')?;
    Some(&rest[start..])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bearer_header() {
        assert_eq!(bearer(b"Bearer abc"), Some(&b"abc"[..]));
        assert_eq!(bearer(b"Basic abc"), None);
        assert_eq!(bearer(b"Bearer "), None);
    }
}
