//! What the `--mqtt-*` flags say, read and checked at start: the broker's address, TLS (the CA
//! bundle and an optional client certificate, read from PEM files) and the credentials, the
//! password kept out of every Debug, log line and metric. Owns reading those flags and files.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};

/// The system's CA bundle trusted when `mqtts://` has no `--mqtt-ca` (Debian's ca-certificates;
/// `SSL_CERT_FILE` names another).
pub const SYSTEM_ROOTS: &str = "/etc/ssl/certs/ca-certificates.crt";

/// The flags and environment as the command line gives them, unread.
#[derive(Default)]
pub struct MqttFlags {
    /// `--mqtt-url`.
    pub url: String,
    /// `--mqtt-prefix`.
    pub prefix: String,
    /// `--mqtt-ca`.
    pub ca: Option<PathBuf>,
    /// `--mqtt-client-cert`.
    pub client_cert: Option<PathBuf>,
    /// `--mqtt-client-key`.
    pub client_key: Option<PathBuf>,
    /// `--mqtt-username`.
    pub username: Option<String>,
    /// `WELDVISION_MQTT_PASSWORD` (never a flag: it would show in `ps`).
    pub password: Option<String>,
    /// `--mqtt-password-file`.
    pub password_file: Option<PathBuf>,
    /// `SSL_CERT_FILE`, the system's roots elsewhere than [`SYSTEM_ROOTS`].
    pub system_roots: Option<PathBuf>,
}

/// Where, under which prefix and as whom to publish, its files read and checked.
#[derive(Clone, PartialEq, Eq)]
pub struct MqttConfig {
    pub host: String,
    pub port: u16,
    pub prefix: String,
    /// `Some` with `mqtts://`.
    pub tls: Option<Tls>,
    pub username: Option<String>,
    password: Option<Password>,
}

/// What a TLS connection trusts and shows the broker.
#[derive(Clone, PartialEq, Eq)]
pub struct Tls {
    /// The CA bundle, PEM.
    pub ca: Vec<u8>,
    /// Where the bundle came from, as log lines and errors name it.
    pub ca_from: CaFrom,
    /// Certificates in the bundle.
    pub ca_certs: usize,
    /// The client certificate chain and its key, PEM.
    pub client: Option<ClientCert>,
}

/// Where the CA bundle came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CaFrom {
    /// `--mqtt-ca FILE`.
    Flag(PathBuf),
    /// No `--mqtt-ca`: the system's roots in this file.
    System(PathBuf),
}

impl fmt::Display for CaFrom {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Flag(p) => write!(f, "the CA in --mqtt-ca {}", p.display()),
            Self::System(p) => write!(
                f,
                "the system's roots ({}; give the broker's CA with --mqtt-ca)",
                p.display()
            ),
        }
    }
}

/// A client certificate and its key (the key is never printed).
#[derive(Clone, PartialEq, Eq)]
pub struct ClientCert {
    pub cert: Vec<u8>,
    pub key: Vec<u8>,
    pub cert_file: PathBuf,
}

/// A password: shown as `<redacted>` by Debug and nowhere else.
#[derive(Clone, PartialEq, Eq)]
struct Password(String);

impl fmt::Debug for Password {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("<redacted>")
    }
}

impl fmt::Debug for MqttConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("MqttConfig")
            .field("host", &self.host)
            .field("port", &self.port)
            .field("prefix", &self.prefix)
            .field("tls", &self.tls)
            .field("username", &self.username)
            .field("password", &self.password)
            .finish()
    }
}

impl fmt::Debug for Tls {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Tls")
            .field("ca_from", &self.ca_from)
            .field("ca_certs", &self.ca_certs)
            .field("client_cert", &self.client.as_ref().map(|c| &c.cert_file))
            .finish()
    }
}

/// The broker as log lines name it: `mqtts://host:port`.
impl fmt::Display for MqttConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let scheme = if self.tls.is_some() { "mqtts" } else { "mqtt" };
        if self.host.contains(':') {
            write!(f, "{scheme}://[{}]:{}", self.host, self.port)
        } else {
            write!(f, "{scheme}://{}:{}", self.host, self.port)
        }
    }
}

impl MqttConfig {
    /// Reads and checks everything the flags name; what to change otherwise. Files are read
    /// here, once: a missing or unreadable file, or one without a PEM certificate (key), fails
    /// the start naming its flag.
    pub fn from_flags(flags: &MqttFlags) -> Result<Self, String> {
        let (host, port, tls) = address(&flags.url)?;
        let prefix = prefix(&flags.prefix)?;
        if !tls {
            for (flag, given) in [
                ("--mqtt-ca", flags.ca.is_some()),
                ("--mqtt-client-cert", flags.client_cert.is_some()),
                ("--mqtt-client-key", flags.client_key.is_some()),
            ] {
                if given {
                    return Err(format!(
                        "{flag} needs TLS: use mqtts://HOST[:PORT] in --mqtt-url (port 8883 by default)"
                    ));
                }
            }
        }
        let client =
            match (&flags.client_cert, &flags.client_key) {
                (Some(_), None) => {
                    return Err(
                        "--mqtt-client-cert needs its key: add --mqtt-client-key FILE (PEM)".into(),
                    )
                }
                (None, Some(_)) => return Err(
                    "--mqtt-client-key needs its certificate: add --mqtt-client-cert FILE (PEM)"
                        .into(),
                ),
                (Some(c), Some(k)) => Some((c.as_path(), k.as_path())),
                (None, None) => None,
            };
        let (username, password) = credentials(flags)?;
        let tls = if tls {
            let ca_from = match &flags.ca {
                Some(p) => CaFrom::Flag(p.clone()),
                None => CaFrom::System(
                    flags
                        .system_roots
                        .clone()
                        .unwrap_or_else(|| PathBuf::from(SYSTEM_ROOTS)),
                ),
            };
            Some(load_tls(ca_from, client)?)
        } else {
            None
        };
        Ok(Self {
            host,
            port,
            prefix,
            tls,
            username,
            password: password.map(Password),
        })
    }

    /// The password, for the CONNECT packet only.
    pub(crate) fn password(&self) -> Option<&str> {
        self.password.as_ref().map(|p| p.0.as_str())
    }

    /// How the connection logs in and what it trusts, for the start's log line (no secret).
    pub fn describe(&self) -> String {
        let mut parts = vec![];
        match &self.username {
            Some(u) if self.password.is_some() => parts.push(format!("user {u:?} with a password")),
            Some(u) => parts.push(format!("user {u:?} without a password")),
            None => parts.push("anonymous".into()),
        }
        if let Some(tls) = &self.tls {
            let plural = if tls.ca_certs == 1 { "" } else { "s" };
            parts.push(format!(
                "TLS trusting {} ({} certificate{plural})",
                tls.ca_from, tls.ca_certs
            ));
            if let Some(c) = &tls.client {
                parts.push(format!("client certificate {}", c.cert_file.display()));
            }
        }
        parts.join(", ")
    }
}

/// `mqtt://HOST[:PORT]` (1883) or `mqtts://HOST[:PORT]` (8883): the host, the port and TLS.
pub(crate) fn address(url: &str) -> Result<(String, u16, bool), String> {
    let (rest, tls) = if let Some(r) = url.strip_prefix("mqtts://") {
        (r, true)
    } else if let Some(r) = url.strip_prefix("mqtt://") {
        (r, false)
    } else {
        // Whatever it is, it is not repeated in case it holds a password.
        return Err(format!(
            "--mqtt-url {:?} must be mqtt://HOST[:PORT] (port 1883) or mqtts://HOST[:PORT] (TLS, port 8883)",
            redacted(url)
        ));
    };
    let rest = rest.trim_end_matches('/');
    if let Some((userinfo, _)) = rest.split_once('@') {
        return Err(if userinfo.contains(':') {
            format!(
                "--mqtt-url {:?} holds a password, which would show in `ps` and in logs: give the user with --mqtt-username and the password in the environment variable WELDVISION_MQTT_PASSWORD or in a file named by --mqtt-password-file",
                redacted(url)
            )
        } else {
            format!(
                "--mqtt-url {:?} holds a user name: give it with --mqtt-username instead",
                redacted(url)
            )
        });
    }
    if rest.contains('/') || rest.is_empty() {
        return Err(format!(
            "--mqtt-url {url:?} must be mqtt[s]://HOST[:PORT], with no path"
        ));
    }
    let default = if tls { 8883 } else { 1883 };
    let (host, port) = if let Some(v6) = rest.strip_prefix('[') {
        // [::1] or [::1]:port
        let (h, after) = v6
            .split_once(']')
            .ok_or_else(|| format!("--mqtt-url {url:?}: an IPv6 host needs its closing ]"))?;
        match after.strip_prefix(':') {
            Some(p) => (h.to_string(), port_of(url, p)?),
            None if after.is_empty() => (h.to_string(), default),
            None => return Err(format!("--mqtt-url {url:?}: [IPv6]:PORT expected")),
        }
    } else {
        match rest.rsplit_once(':') {
            Some((h, p)) => (h.to_string(), port_of(url, p)?),
            None => (rest.to_string(), default),
        }
    };
    if host.is_empty() {
        return Err(format!("--mqtt-url {url:?} has no host"));
    }
    Ok((host, port, tls))
}

fn port_of(url: &str, p: &str) -> Result<u16, String> {
    p.parse::<u16>()
        .ok()
        .filter(|&p| p > 0)
        .ok_or_else(|| format!("--mqtt-url {url:?}: the port {p:?} is not a number 1-65535"))
}

/// The URL with anything before an `@` in its authority replaced, for error messages.
fn redacted(url: &str) -> String {
    let (scheme, rest) = url.split_once("://").unwrap_or(("", url));
    match rest.split_once('@') {
        Some((_, host)) => format!("{scheme}://***@{host}"),
        None => url.to_string(),
    }
}

/// The topic prefix without its outer slashes.
pub(crate) fn prefix(prefix: &str) -> Result<String, String> {
    let prefix = prefix.trim_matches('/');
    if prefix.is_empty() || prefix.contains(['+', '#']) {
        return Err(format!(
            "--mqtt-prefix {prefix:?} must be a non-empty topic without + or #"
        ));
    }
    Ok(prefix.to_string())
}

/// The user name and the password (from the environment or its file, one of them).
fn credentials(flags: &MqttFlags) -> Result<(Option<String>, Option<String>), String> {
    let username = flags.username.clone().filter(|u| !u.is_empty());
    let from_env = flags.password.clone().filter(|p| !p.is_empty());
    let from_file = match &flags.password_file {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| {
                format!(
                    "--mqtt-password-file {}: cannot read it ({e})",
                    path.display()
                )
            })?;
            let password = text.trim_end_matches(['\n', '\r']);
            if password.is_empty() {
                return Err(format!(
                    "--mqtt-password-file {} is empty: write the password in it",
                    path.display()
                ));
            }
            Some(password.to_string())
        }
        None => None,
    };
    let password = match (from_env, from_file) {
        (Some(_), Some(_)) => {
            return Err(
                "WELDVISION_MQTT_PASSWORD and --mqtt-password-file are both given: keep one".into(),
            )
        }
        (a, b) => a.or(b),
    };
    if password.is_some() && username.is_none() {
        return Err(
            "an MQTT password (WELDVISION_MQTT_PASSWORD or --mqtt-password-file) needs its user: add --mqtt-username".into(),
        );
    }
    Ok((username, password))
}

/// Reads the CA bundle and the client certificate and checks them as the connection will use
/// them (rustls with aws-lc-rs): certificates parse, the key is the certificate's.
fn load_tls(ca_from: CaFrom, client: Option<(&Path, &Path)>) -> Result<Tls, String> {
    let (flag, path) = match &ca_from {
        CaFrom::Flag(p) => ("--mqtt-ca".to_string(), p.clone()),
        CaFrom::System(p) => (
            "the system's CA bundle (mqtts:// without --mqtt-ca)".to_string(),
            p.clone(),
        ),
    };
    let ca = read(&flag, &path).map_err(|e| match &ca_from {
        CaFrom::System(_) => {
            format!("{e}: give the broker's CA with --mqtt-ca FILE, or install ca-certificates")
        }
        CaFrom::Flag(_) => e,
    })?;
    let certs = certificates(&flag, &path, &ca)?;
    let mut roots = rustls::RootCertStore::empty();
    let (added, _) = roots.add_parsable_certificates(certs);
    if added == 0 {
        return Err(format!(
            "{flag} {}: none of its certificates is a usable CA certificate",
            path.display()
        ));
    }
    let builder = rustls::ClientConfig::builder_with_provider(Arc::new(provider()))
        .with_safe_default_protocol_versions()
        .map_err(|e| format!("TLS set-up: {e}"))?
        .with_root_certificates(roots);
    let client = match client {
        Some((cert_file, key_file)) => {
            let cert = read("--mqtt-client-cert", cert_file)?;
            let chain = certificates("--mqtt-client-cert", cert_file, &cert)?;
            let key = read("--mqtt-client-key", key_file)?;
            let der = PrivateKeyDer::from_pem_slice(&key).map_err(|e| {
                format!(
                    "--mqtt-client-key {}: no PEM private key in it (BEGIN PRIVATE KEY, RSA PRIVATE KEY or EC PRIVATE KEY): {e}",
                    key_file.display()
                )
            })?;
            builder.with_client_auth_cert(chain, der).map_err(|e| {
                format!(
                    "--mqtt-client-key {} does not go with --mqtt-client-cert {}: {e}",
                    key_file.display(),
                    cert_file.display()
                )
            })?;
            Some(ClientCert {
                cert,
                key,
                cert_file: cert_file.to_path_buf(),
            })
        }
        None => None,
    };
    Ok(Tls {
        ca,
        ca_from,
        ca_certs: added,
        client,
    })
}

fn read(flag: &str, path: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("{flag} {}: cannot read it ({e})", path.display()))
}

/// Every PEM certificate in a file; none, or a broken one, is an error naming the flag.
fn certificates(
    flag: &str,
    path: &Path,
    pem: &[u8],
) -> Result<Vec<CertificateDer<'static>>, String> {
    let certs = CertificateDer::pem_slice_iter(pem)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| format!("{flag} {}: not valid PEM ({e})", path.display()))?;
    if certs.is_empty() {
        return Err(format!(
            "{flag} {}: no PEM certificate in it (-----BEGIN CERTIFICATE-----)",
            path.display()
        ));
    }
    Ok(certs)
}

/// The crypto rustls uses here: aws-lc-rs, the one the service's rustls is built with.
fn provider() -> rustls::crypto::CryptoProvider {
    rustls::crypto::aws_lc_rs::default_provider()
}

/// Makes aws-lc-rs the process's rustls provider unless one is already set, so that a TLS
/// connection never depends on which providers the dependency graph happens to enable.
pub fn install_crypto_provider() {
    // Err: another provider was installed first, which is as good.
    let _ = provider().install_default();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flags(url: &str) -> MqttFlags {
        MqttFlags {
            url: url.into(),
            prefix: "weldvision".into(),
            ..Default::default()
        }
    }

    #[test]
    fn urls_give_host_port_and_tls_or_say_what_to_write() {
        assert_eq!(
            address("mqtt://127.0.0.1:18830").unwrap(),
            ("127.0.0.1".into(), 18830, false)
        );
        assert_eq!(address("mqtt://broker").unwrap().1, 1883);
        assert_eq!(
            address("mqtts://broker.plant").unwrap(),
            ("broker.plant".into(), 8883, true)
        );
        assert_eq!(
            address("mqtts://[::1]:8884/").unwrap(),
            ("::1".into(), 8884, true)
        );
        assert_eq!(address("mqtts://[::1]").unwrap().1, 8883);
        for (url, says) in [
            ("tcp://x:1883", "mqtts://"),
            ("mqtt://x:port", "port"),
            ("mqtt://x:0", "port"),
            ("mqtt://x/topic", "no path"),
            ("mqtt://:1883", "no host"),
            ("mqtt://u@x", "--mqtt-username"),
        ] {
            let e = address(url).unwrap_err();
            assert!(e.contains(says), "{url}: {e}");
        }
    }

    #[test]
    fn a_password_in_the_url_is_refused_without_repeating_it() {
        for url in [
            "mqtt://weld:s3cr3t@x",
            "mqtts://weld:s3cr3t@x:8883",
            "tcp://weld:s3cr3t@x",
        ] {
            let e = MqttConfig::from_flags(&flags(url)).unwrap_err();
            assert!(!e.contains("s3cr3t"), "{e}");
            if !url.starts_with("tcp") {
                assert!(e.contains("WELDVISION_MQTT_PASSWORD"), "{e}");
                assert!(e.contains("--mqtt-password-file"), "{e}");
            }
        }
    }

    #[test]
    fn prefixes_lose_their_slashes_and_refuse_wildcards() {
        assert_eq!(prefix("/plant/cell-3/").unwrap(), "plant/cell-3");
        assert!(prefix("a/#").unwrap_err().contains("+ or #"));
        assert!(prefix("/").is_err());
    }

    #[test]
    fn tls_files_with_plain_mqtt_are_refused_saying_mqtts() {
        for f in [
            MqttFlags {
                ca: Some("ca.pem".into()),
                ..flags("mqtt://x")
            },
            MqttFlags {
                client_cert: Some("c.pem".into()),
                client_key: Some("k.pem".into()),
                ..flags("mqtt://x")
            },
        ] {
            let e = MqttConfig::from_flags(&f).unwrap_err();
            assert!(e.contains("use mqtts://"), "{e}");
        }
    }

    #[test]
    fn a_client_certificate_needs_its_key_and_the_other_way_round() {
        let e = MqttConfig::from_flags(&MqttFlags {
            client_cert: Some("c.pem".into()),
            ..flags("mqtts://x")
        })
        .unwrap_err();
        assert!(e.contains("add --mqtt-client-key"), "{e}");
        let e = MqttConfig::from_flags(&MqttFlags {
            client_key: Some("k.pem".into()),
            ..flags("mqtts://x")
        })
        .unwrap_err();
        assert!(e.contains("add --mqtt-client-cert"), "{e}");
    }

    #[test]
    fn files_that_are_missing_or_hold_no_pem_fail_naming_the_flag_and_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nothing.pem");
        let e = MqttConfig::from_flags(&MqttFlags {
            ca: Some(missing.clone()),
            ..flags("mqtts://x")
        })
        .unwrap_err();
        assert!(e.contains("--mqtt-ca") && e.contains("nothing.pem"), "{e}");
        let text = dir.path().join("notes.txt");
        std::fs::write(&text, "not a certificate\n").unwrap();
        let e = MqttConfig::from_flags(&MqttFlags {
            ca: Some(text.clone()),
            ..flags("mqtts://x")
        })
        .unwrap_err();
        assert!(
            e.contains("--mqtt-ca") && e.contains("no PEM certificate"),
            "{e}"
        );
        // The system's roots, when they are absent, say to give --mqtt-ca.
        let e = MqttConfig::from_flags(&MqttFlags {
            system_roots: Some(missing.clone()),
            ..flags("mqtts://x")
        })
        .unwrap_err();
        assert!(e.contains("--mqtt-ca FILE"), "{e}");
        let e = MqttConfig::from_flags(&MqttFlags {
            password_file: Some(missing),
            username: Some("u".into()),
            ..flags("mqtt://x")
        })
        .unwrap_err();
        assert!(e.contains("--mqtt-password-file"), "{e}");
    }

    #[test]
    fn passwords_come_from_one_place_with_a_user_and_their_file_loses_its_newline() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("password");
        std::fs::write(&file, "hunter2-from-file\n").unwrap();
        let c = MqttConfig::from_flags(&MqttFlags {
            username: Some("weld".into()),
            password_file: Some(file.clone()),
            ..flags("mqtt://x")
        })
        .unwrap();
        assert_eq!(c.password(), Some("hunter2-from-file"));
        let e = MqttConfig::from_flags(&MqttFlags {
            password: Some("p".into()),
            ..flags("mqtt://x")
        })
        .unwrap_err();
        assert!(e.contains("add --mqtt-username"), "{e}");
        let e = MqttConfig::from_flags(&MqttFlags {
            username: Some("weld".into()),
            password: Some("p".into()),
            password_file: Some(file),
            ..flags("mqtt://x")
        })
        .unwrap_err();
        assert!(e.contains("keep one"), "{e}");
        let empty = dir.path().join("empty");
        std::fs::write(&empty, "\n").unwrap();
        let e = MqttConfig::from_flags(&MqttFlags {
            username: Some("weld".into()),
            password_file: Some(empty),
            ..flags("mqtt://x")
        })
        .unwrap_err();
        assert!(e.contains("is empty"), "{e}");
    }

    #[test]
    fn debug_and_the_start_line_never_show_the_password() {
        let c = MqttConfig::from_flags(&MqttFlags {
            username: Some("weld".into()),
            password: Some("hunter2-very-secret".into()),
            ..flags("mqtt://broker:1884")
        })
        .unwrap();
        assert_eq!(c.password(), Some("hunter2-very-secret"));
        for shown in [
            format!("{c:?}"),
            format!("{c:#?}"),
            c.to_string(),
            c.describe(),
        ] {
            assert!(!shown.contains("hunter2"), "{shown}");
        }
        assert!(format!("{c:?}").contains("<redacted>"));
        assert_eq!(c.to_string(), "mqtt://broker:1884");
        assert!(c.describe().contains("user \"weld\" with a password"));
    }
}
