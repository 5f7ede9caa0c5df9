//! Bearer-token auth of API.md "Conventions": tokens with a role (`read`, `write`, `admin`) from
//! `WELDVISION_TOKENS` or a file, checked in constant time on every `/v1` route. Owns who may
//! call what; never logs a token, never touches the store.

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{header, HeaderValue, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};

use super::error::ApiError;

/// What a token may do: `read` GETs and streams that keep no record (and POSTs that store
/// nothing: measuring one frame, projecting pixels, the cross-hair geometry); `write` also
/// calibrates, imports, sets poses, planes, hand-eye and scales, and streams that keep a weld
/// record (what an MES or a cell's PC needs); `admin` also deletes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    Read,
    Write,
    Admin,
}

impl Role {
    /// The role's name in token files and messages.
    pub fn name(self) -> &'static str {
        match self {
            Role::Read => "read",
            Role::Write => "write",
            Role::Admin => "admin",
        }
    }
}

/// Who sent a request, put in its extensions by [`require`]: the token's role and name. With
/// auth off every caller is `admin` and has no token name.
#[derive(Debug, Clone)]
pub struct Caller {
    pub role: Role,
    pub token: Option<Arc<str>>,
}

/// The configured tokens, kept only as SHA-256 digests. Empty: auth is off.
#[derive(Clone, Default)]
pub struct Tokens(Arc<Vec<Known>>);

/// One configured token: its SHA-256, role and name.
type Known = ([u8; 32], Role, Arc<str>);

/// Names and roles only: a token (or its digest) is never printed.
impl std::fmt::Debug for Tokens {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list()
            .entries(self.0.iter().map(|(_, role, name)| (role, name)))
            .finish()
    }
}

impl Tokens {
    /// Parses `role:token` entries separated by commas, newlines or spaces (`#` starts a comment
    /// line; an optional third field `role:token:name` names the token in logs).
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut out = Vec::new();
        for (i, entry) in text
            .lines()
            .filter(|l| !l.trim_start().starts_with('#'))
            .flat_map(|l| l.split([',', ' ', '\t']))
            .map(str::trim)
            .filter(|e| !e.is_empty())
            .enumerate()
        {
            let mut parts = entry.splitn(3, ':');
            let role = match parts.next() {
                Some("read") => Role::Read,
                Some("write") => Role::Write,
                Some("admin") => Role::Admin,
                _ => {
                    return Err(format!(
                        "token entry {} does not start with read:, write: or admin: (entries are role:token[:name])",
                        i + 1
                    ))
                }
            };
            let token = parts.next().unwrap_or_default();
            if token.len() < 16 {
                return Err(format!(
                    "token entry {} is shorter than 16 characters; use long random tokens (e.g. openssl rand -hex 24)",
                    i + 1
                ));
            }
            let name = parts
                .next()
                .map(Arc::<str>::from)
                .unwrap_or_else(|| format!("token {}", i + 1).into());
            out.push((digest(token), role, name));
        }
        Ok(Self(Arc::new(out)))
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// The role and name of a presented token. Every configured digest is compared, each in
    /// constant time, so neither the match nor its position shows in the timing.
    fn check(&self, presented: &str) -> Option<(Role, &Arc<str>)> {
        let d = digest(presented);
        let mut found = None;
        for (want, role, name) in self.0.iter() {
            let diff = want
                .iter()
                .zip(d.iter())
                .fold(0u8, |acc, (a, b)| acc | (a ^ b));
            if diff == 0 {
                found = Some((*role, name));
            }
        }
        found
    }
}

fn digest(token: &str) -> [u8; 32] {
    Sha256::digest(token.as_bytes()).into()
}

/// The role a request needs: `None` for open routes. A stream upgrade needs `read`; a stream
/// whose `start` keeps a weld record needs `write`, checked at the start (stream/mod.rs).
pub fn needed(method: &Method, path: &str) -> Option<Role> {
    if !path.starts_with("/v1/") {
        return None; // /healthz, /readyz, /metrics, /openapi.json, /docs, the dashboard
    }
    Some(if method == Method::DELETE {
        Role::Admin
    } else if changes_store(method, path) {
        Role::Write
    } else {
        Role::Read
    })
}

/// True for a `/v1/` request that changes stored data: every method but GET and HEAD, except
/// the POSTs that only compute (measuring one frame, projecting pixels, the cross-hair).
pub fn changes_store(method: &Method, path: &str) -> bool {
    if !path.starts_with("/v1/") || method == Method::GET || method == Method::HEAD {
        return false;
    }
    let stores_nothing = method == Method::POST
        && (path.ends_with("/measure")
            || path.ends_with("/project")
            || path.ends_with("/crosshair"));
    !stores_nothing
}

/// The token of a request: `Authorization: Bearer …`, or `?token=` on a WebSocket upgrade.
fn presented(req: &Request) -> Option<String> {
    if let Some(v) = req.headers().get(header::AUTHORIZATION) {
        let v = v.to_str().ok()?;
        let (scheme, token) = v.split_once(' ')?;
        return scheme
            .eq_ignore_ascii_case("bearer")
            .then(|| token.trim().to_string());
    }
    let upgrade = req
        .headers()
        .get(header::UPGRADE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.eq_ignore_ascii_case("websocket"));
    if !upgrade {
        return None;
    }
    req.uri().query()?.split('&').find_map(|kv| {
        let (k, v) = kv.split_once('=')?;
        (k == "token").then(|| percent_decode(v))
    })
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = b
                .get(i + 1..i + 3)
                .and_then(|h| std::str::from_utf8(h).ok())
                .and_then(|h| u8::from_str_radix(h, 16).ok());
            if let Some(v) = hex {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The middleware: open routes pass, the others need a token of the role they need; the
/// caller goes into the request's extensions for the routes (and the per-token rate limit).
pub async fn require(State(tokens): State<Tokens>, mut req: Request, next: Next) -> Response {
    if tokens.is_empty() {
        req.extensions_mut().insert(Caller {
            role: Role::Admin,
            token: None,
        });
        return next.run(req).await;
    }
    let Some(need) = needed(req.method(), req.uri().path()) else {
        return next.run(req).await;
    };
    let Some(token) = presented(&req) else {
        return challenge(ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "this route needs a token: send Authorization: Bearer <token> (WebSockets may use ?token=<token>)",
        ));
    };
    match tokens.check(&token) {
        None => challenge(ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "the token is not one this service knows; check it against WELDVISION_TOKENS or the tokens file",
        )),
        Some((role, name)) if role < need => {
            tracing::info!(token = %name, role = role.name(), needs = need.name(), path = req.uri().path(), "refused: the token's role is too low for the route");
            forbidden(req.method(), req.uri().path(), role, need)
        }
        Some((role, name)) => {
            req.extensions_mut().insert(Caller {
                role,
                token: Some(name.clone()),
            });
            next.run(req).await
        }
    }
}

/// The 403 of a token whose role is below the route's, saying which role it needs.
fn forbidden(method: &Method, path: &str, role: Role, need: Role) -> Response {
    let what = if need == Role::Admin {
        "deletes stored data and needs an admin token"
    } else {
        "stores data and needs a write (or admin) token"
    };
    ApiError::new(
        StatusCode::FORBIDDEN,
        "forbidden",
        format!(
            "{method} {path} {what}; this one is a {} token",
            role.name()
        ),
    )
    .into_response()
}

fn challenge(e: ApiError) -> Response {
    let mut r = e.into_response();
    r.headers_mut().insert(
        header::WWW_AUTHENTICATE,
        HeaderValue::from_static("Bearer realm=\"weldvision\""),
    );
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_parse_with_roles_and_refuse_short_or_roleless_entries() {
        let t = Tokens::parse(
            "# cell tokens\nread:0123456789abcdef:mes, admin:fedcba9876543210fedc\nwrite:0000111122223333:cell\n",
        )
        .unwrap();
        assert_eq!(t.len(), 3);
        assert_eq!(
            t.check("0123456789abcdef").map(|(r, n)| (r, n.to_string())),
            Some((Role::Read, "mes".to_string()))
        );
        assert_eq!(t.check("0000111122223333").map(|r| r.0), Some(Role::Write));
        assert_eq!(
            t.check("fedcba9876543210fedc").map(|r| r.0),
            Some(Role::Admin)
        );
        assert_eq!(t.check("0123456789abcdeF"), None);
        assert_eq!(t.check(""), None);
        assert!(Tokens::parse("read:short").unwrap_err().contains("16"));
        assert!(Tokens::parse("writer:0123456789abcdef")
            .unwrap_err()
            .contains("read:, write: or admin:"));
        assert!(Tokens::parse("").unwrap().is_empty());
    }

    #[test]
    fn each_route_class_needs_its_role() {
        assert_eq!(needed(&Method::GET, "/healthz"), None);
        assert_eq!(needed(&Method::GET, "/metrics"), None);
        assert_eq!(needed(&Method::GET, "/openapi.json"), None);
        assert_eq!(needed(&Method::GET, "/"), None);
        assert_eq!(needed(&Method::GET, "/v1/models"), Some(Role::Read));
        assert_eq!(needed(&Method::GET, "/v1/stream"), Some(Role::Read));
        assert_eq!(
            needed(&Method::POST, "/v1/models/x/measure"),
            Some(Role::Read)
        );
        assert_eq!(
            needed(&Method::POST, "/v1/models/calibrate"),
            Some(Role::Write)
        );
        assert_eq!(needed(&Method::DELETE, "/v1/models/x"), Some(Role::Admin));
        assert_eq!(needed(&Method::DELETE, "/v1/welds/w"), Some(Role::Admin));
        assert_eq!(
            needed(&Method::PUT, "/v1/models/x/extrinsics"),
            Some(Role::Write)
        );
        assert_eq!(
            needed(&Method::POST, "/v1/models/x/hand-eye"),
            Some(Role::Write)
        );
    }

    #[test]
    fn query_tokens_are_percent_decoded() {
        assert_eq!(percent_decode("a%2Bb%3D"), "a+b=");
        assert_eq!(percent_decode("%zz%4"), "%zz%4");
    }
}
