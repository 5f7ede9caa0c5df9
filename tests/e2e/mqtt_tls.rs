//! MQTT for plants against a real broker: mosquitto with TLS (a CA, server and client
//! certificates made here with openssl) and a password file. Over mqtts:// with the password
//! from the environment the events and the retained verdict arrive; with a wrong password the
//! service is ready and stores the judged record, logs the refusal once and counts it in
//! /metrics, the password nowhere; a broker requiring a client certificate accepts ours and
//! refuses a client without one, and a foreign CA is named. Owns the certificates and these
//! checks (the broker's process is mqtt.rs's).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use futures_util::SinkExt;
use rumqttc::{MqttOptions, TlsConfiguration, Transport};
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;
use weldvision_synth::torch::TorchRig;

use crate::harness::Server;
use crate::mqtt::{mosquitto, retained, subscribe_with, Broker, Inbox};
use crate::stream::{beads, calibrated_and_posed, seeds, started, until_summary};
use crate::welds::{band_and_events, envelope, weld_path, MIN_FRAMES};

const USER: &str = "cell-3";
const PASSWORD: &str = "tls-e2e-Pa55-right";
const WRONG: &str = "tls-e2e-Pa55-wrong";

/// openssl, or why the test cannot run (a failure under CI, where scripts/test installs it).
fn openssl() -> bool {
    let found = Command::new("openssl").arg("version").output().is_ok();
    if !found {
        assert!(
            std::env::var_os("CI").is_none(),
            "openssl is not installed and CI is set: scripts/test installs it"
        );
        eprintln!("SKIPPED mqtt TLS e2e: openssl is not installed (apt-get install openssl)");
    }
    found
}

/// Runs a command that must succeed, saying what it printed when not.
fn run(cmd: &mut Command) {
    let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?}: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A CA and the certificates it signs, PEM files in `dir`.
struct Pki {
    dir: PathBuf,
}

impl Pki {
    /// A CA named `name` (key and self-signed certificate) in `dir`.
    fn new(dir: &Path, name: &str) -> Self {
        let pki = Self {
            dir: dir.join(name),
        };
        std::fs::create_dir_all(&pki.dir).unwrap();
        run(Command::new("openssl")
            .args([
                "req",
                "-x509",
                "-newkey",
                "ec",
                "-pkeyopt",
                "ec_paramgen_curve:prime256v1",
            ])
            .args(["-nodes", "-days", "2", "-subj"])
            .arg(format!("/CN=weldvision e2e {name}"))
            .args(["-addext", "basicConstraints=critical,CA:TRUE"])
            .args(["-addext", "keyUsage=critical,keyCertSign,cRLSign"])
            .arg("-keyout")
            .arg(pki.file("ca.key"))
            .arg("-out")
            .arg(pki.file("ca.pem")));
        pki
    }

    fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    fn ca(&self) -> PathBuf {
        self.file("ca.pem")
    }

    /// `NAME.pem` and `NAME.key`, signed by the CA, with these extensions (subjectAltName,
    /// extendedKeyUsage).
    fn issue(&self, name: &str, subject: &str, extensions: &str) -> (PathBuf, PathBuf) {
        let (cert, key, csr) = (
            self.file(&format!("{name}.pem")),
            self.file(&format!("{name}.key")),
            self.file(&format!("{name}.csr")),
        );
        run(Command::new("openssl")
            .args([
                "req",
                "-new",
                "-newkey",
                "ec",
                "-pkeyopt",
                "ec_paramgen_curve:prime256v1",
            ])
            .args(["-nodes", "-subj", subject])
            .arg("-keyout")
            .arg(&key)
            .arg("-out")
            .arg(&csr));
        let ext = self.file(&format!("{name}.ext"));
        std::fs::write(
            &ext,
            format!(
                "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n{extensions}\n"
            ),
        )
        .unwrap();
        run(Command::new("openssl")
            .args(["x509", "-req", "-days", "2", "-CAcreateserial"])
            .arg("-in")
            .arg(&csr)
            .arg("-CA")
            .arg(self.ca())
            .arg("-CAkey")
            .arg(self.file("ca.key"))
            .arg("-extfile")
            .arg(&ext)
            .arg("-out")
            .arg(&cert));
        (cert, key)
    }
}

/// A mosquitto with TLS only, on loopback, for `127.0.0.1` and `localhost`: with `password`
/// the user `USER` with `PASSWORD` and no anonymous clients, with `require_certificate` a
/// client certificate signed by the CA.
fn tls_broker(bin: &Path, pki: &Pki, password: bool, require_certificate: bool) -> Broker {
    let (cert, key) = pki.issue(
        "server",
        "/CN=localhost",
        "subjectAltName=IP:127.0.0.1,DNS:localhost\nextendedKeyUsage=serverAuth",
    );
    let ca = pki.ca();
    Broker::start_with(bin, |dir, port| {
        let mut conf = format!(
            "user root\nlog_dest stderr\nlog_type all\npersistence false\nlistener {port} 127.0.0.1\ncafile {}\ncertfile {}\nkeyfile {}\n",
            ca.display(),
            cert.display(),
            key.display()
        );
        if password {
            let passwd = dir.join("passwd");
            run(Command::new("mosquitto_passwd")
                .args(["-b", "-c"])
                .arg(&passwd)
                .args([USER, PASSWORD]));
            conf += &format!(
                "allow_anonymous false\npassword_file {}\n",
                passwd.display()
            );
        } else {
            conf += "allow_anonymous true\n";
        }
        if require_certificate {
            conf += "require_certificate true\n";
        }
        conf
    })
}

/// A subscriber's options over TLS trusting `pki`'s CA, logged in as `USER`, with a client
/// certificate if given.
fn tls_options(id: &str, port: u16, pki: &Pki, client: Option<(&Path, &Path)>) -> MqttOptions {
    // The test's own rustls (the same build as the service's) gets its provider as the
    // service does.
    let _ = rustls::crypto::aws_lc_rs::default_provider().install_default();
    let mut options = MqttOptions::new(id, "127.0.0.1", port);
    options.set_transport(Transport::Tls(TlsConfiguration::Simple {
        ca: std::fs::read(pki.ca()).unwrap(),
        alpn: None,
        client_auth: client.map(|(c, k)| (std::fs::read(c).unwrap(), std::fs::read(k).unwrap())),
    }));
    options.set_credentials(USER, PASSWORD);
    options
}

/// Streams a 40-frame weld `weld_id` with a band its widths cross and stops it: the summary and
/// the events its truth says.
async fn weld(server: &Server, weld_id: &str) -> (Value, Vec<(usize, usize)>) {
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(server, &rig).await;
    let scene = beads(40, 11);
    let truth: Vec<f64> = scene.frames.iter().map(|f| f.width_mm).collect();
    let (high, expected) = band_and_events(&truth);
    let (mut ws, _) = started(server, json!({"type":"start","model_id":id,"measure":["width"],"width":{"seeds":seeds(&scene)},
        "mode":"lossless","record":{"weld_id":weld_id,"part":"P-7","tolerance":{"width_mm":[5.0,high]},"min_frames":MIN_FRAMES}})).await;
    for i in 0..truth.len() {
        ws.send(Message::Binary(envelope(&scene, i, i as u64).into()))
            .await
            .unwrap();
    }
    ws.send(Message::Text(json!({"type":"stop"}).to_string().into()))
        .await
        .unwrap();
    let (measured, summary) = until_summary(&mut ws).await;
    assert_eq!(measured.len(), truth.len(), "every frame measured");
    assert_eq!(summary["record"]["events"], expected.len(), "{summary}");
    (summary, expected)
}

/// Waits until `inbox` holds every event's open and close for `weld_id` and its verdict;
/// what is still missing after 30 s otherwise.
async fn arrived(inbox: &Inbox, weld_id: &str, events: usize) -> Vec<String> {
    let topic = |leaf: &str| format!("weldvision/welds/{weld_id}/{leaf}");
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let seen = inbox.lock().unwrap().clone();
        let count = |state: &str| {
            seen.iter()
                .filter(|(t, b, _)| *t == topic("event") && b["state"] == state)
                .count()
        };
        let mut missing = vec![];
        for state in ["open", "closed"] {
            if count(state) < events {
                missing.push(format!("{} of {events} {state}", count(state)));
            }
        }
        if !seen
            .iter()
            .any(|(t, b, _)| *t == topic("verdict") && b["verdict"] == "fail")
        {
            missing.push("verdict".into());
        }
        if missing.is_empty() || Instant::now() > deadline {
            return missing;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// The value of a metric line `name` (with its labels) in the /metrics text, 0 when absent.
fn metric(text: &str, name: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.trim().parse().ok())
        .unwrap_or(0.0)
}

/// Waits up to 20 s for `ok(metrics text, log)`; the last of both otherwise.
async fn until(server: &Server, ok: impl Fn(&str, &str) -> bool) -> (String, String) {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let (metrics, log) = (server.metrics().await, server.log());
        if ok(&metrics, &log) || Instant::now() > deadline {
            return (metrics, log);
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// Starts the service in a blocking task (the harness waits for /readyz).
async fn serve(args: Vec<String>, env: Vec<(&'static str, String)>) -> Server {
    tokio::task::spawn_blocking(move || {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let env: Vec<(&str, &str)> = env.iter().map(|(k, v)| (*k, v.as_str())).collect();
        Server::start_logged(&args, &env)
    })
    .await
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_mqtts_with_a_password_events_and_the_retained_verdict_arrive() {
    let Some(bin) = mosquitto() else { return };
    if !openssl() {
        return;
    }
    let temp = tempfile::tempdir().unwrap();
    let pki = Pki::new(temp.path(), "plant-ca");
    let broker = tls_broker(&bin, &pki, true, false);
    let inbox = subscribe_with(tls_options("e2e-tls-subscriber", broker.port, &pki, None));
    let server = serve(
        vec![
            format!("--mqtt-url=mqtts://127.0.0.1:{}", broker.port),
            format!("--mqtt-ca={}", pki.ca().display()),
            format!("--mqtt-username={USER}"),
        ],
        vec![("WELDVISION_MQTT_PASSWORD", PASSWORD.into())],
    )
    .await;
    let weld_id = "P-7/seam-tls";
    let (_, expected) = weld(&server, weld_id).await;
    let missing = arrived(&inbox, weld_id, expected.len()).await;
    assert!(
        missing.is_empty(),
        "not received over TLS: {missing:?}; the service's log:\n{}\nthe broker's:\n{}",
        server.log(),
        broker.log()
    );
    // A subscriber that comes after the weld gets the verdict at once: it is retained.
    let (kept, verdict) = retained(
        tls_options("e2e-tls-late", broker.port, &pki, None),
        &format!("weldvision/welds/{weld_id}/verdict"),
    )
    .await;
    assert!(kept, "retained");
    assert_eq!(verdict["weld_id"], weld_id);
    assert_eq!(verdict["event_count"], expected.len());
    let metrics = server.metrics().await;
    assert_eq!(
        metric(&metrics, "weldvision_mqtt_connected"),
        1.0,
        "{metrics}"
    );
    for reason in ["auth", "tls", "network", "protocol"] {
        let line = format!("weldvision_mqtt_connect_errors_total{{reason=\"{reason}\"}}");
        assert!(metrics.contains(&line), "{line} shown at 0: {metrics}");
        assert_eq!(metric(&metrics, &line), 0.0, "{metrics}");
    }
    assert!(metric(&metrics, "weldvision_mqtt_sent_total{qos=\"qos1\"}") > 0.0);
    let log = server.log();
    assert!(
        !log.contains(PASSWORD) && !metrics.contains(PASSWORD),
        "{log}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_wrong_password_is_said_once_and_counted_and_records_are_stored_all_the_same() {
    let Some(bin) = mosquitto() else { return };
    if !openssl() {
        return;
    }
    let temp = tempfile::tempdir().unwrap();
    let pki = Pki::new(temp.path(), "plant-ca");
    let broker = tls_broker(&bin, &pki, true, false);
    let file = temp.path().join("mqtt-password");
    std::fs::write(&file, format!("{WRONG}\n")).unwrap();
    let server = serve(
        vec![
            format!("--mqtt-url=mqtts://127.0.0.1:{}", broker.port),
            format!("--mqtt-ca={}", pki.ca().display()),
            format!("--mqtt-username={USER}"),
            format!("--mqtt-password-file={}", file.display()),
        ],
        // One JSON object a line: the fields read as the log shipper reads them.
        vec![("WELDVISION_LOG_FORMAT", "json".into())],
    )
    .await;
    let ready = reqwest::get(server.at("/readyz")).await.unwrap();
    assert_eq!(ready.status(), 200, "ready whatever the broker says");
    let weld_id = "P-7/seam-refused";
    let (summary, expected) = weld(&server, weld_id).await;
    assert_eq!(summary["record"]["verdict"], "fail", "{summary}");
    let stored: Value = reqwest::get(server.at(&weld_path(weld_id)))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(stored["status"], "done", "{stored}");
    assert_eq!(stored["verdict"], "fail", "{stored}");
    assert_eq!(
        stored["events"].as_array().map(Vec::len),
        Some(expected.len())
    );

    let refusal = "the broker refused the credentials";
    let errors = "weldvision_mqtt_connect_errors_total{reason=\"auth\"}";
    // Retries back off (1, 2, 4 s ...): by now at least two attempts.
    let (metrics, log) = until(&server, |m, l| {
        l.contains(refusal) && metric(m, errors) >= 2.0
    })
    .await;
    assert!(
        log.contains(refusal),
        "no refusal in the log:\n{log}\nthe broker's:\n{}",
        broker.log()
    );
    assert!(metric(&metrics, errors) >= 2.0, "{metrics}");
    assert_eq!(
        metric(&metrics, "weldvision_mqtt_connected"),
        0.0,
        "{metrics}"
    );
    let line = log.lines().find(|l| l.contains(refusal)).unwrap();
    eprintln!("the refusal as logged: {line}");
    let said: Value = serde_json::from_str(line).unwrap();
    assert_eq!(said["level"], "ERROR", "{line}");
    assert_eq!(said["fields"]["reason"], "auth", "{line}");
    assert_eq!(
        said["fields"]["broker"],
        format!("mqtts://127.0.0.1:{}", broker.port),
        "names the broker: {line}"
    );
    assert_eq!(
        log.matches(refusal).count(),
        1,
        "said once, not at every retry:\n{log}"
    );
    for text in [&log, &metrics] {
        assert!(!text.contains(WRONG), "the password is shown: {text}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_broker_requiring_a_client_certificate_takes_ours_and_tls_refusals_say_why() {
    let Some(bin) = mosquitto() else { return };
    if !openssl() {
        return;
    }
    let temp = tempfile::tempdir().unwrap();
    let pki = Pki::new(temp.path(), "plant-ca");
    let broker = tls_broker(&bin, &pki, false, true);
    let (cert, key) = pki.issue(
        "weldvision",
        "/CN=weldvision-cell-3",
        "extendedKeyUsage=clientAuth",
    );
    let url = format!("--mqtt-url=mqtts://127.0.0.1:{}", broker.port);
    let ca = format!("--mqtt-ca={}", pki.ca().display());
    let with_cert = serve(
        vec![
            url.clone(),
            ca.clone(),
            format!("--mqtt-client-cert={}", cert.display()),
            format!("--mqtt-client-key={}", key.display()),
        ],
        vec![],
    )
    .await;
    let without = serve(vec![url.clone(), ca.clone()], vec![]).await;
    let other = Pki::new(temp.path(), "other-ca");
    let foreign = serve(
        vec![url.clone(), format!("--mqtt-ca={}", other.ca().display())],
        vec![],
    )
    .await;

    let connected = "weldvision_mqtt_connected";
    let tls_errors = "weldvision_mqtt_connect_errors_total{reason=\"tls\"}";
    let (metrics, log) = until(&with_cert, |m, _| metric(m, connected) == 1.0).await;
    assert_eq!(
        metric(&metrics, connected),
        1.0,
        "not connected with the client certificate: {log}\nthe broker's:\n{}",
        broker.log()
    );
    assert_eq!(metric(&metrics, tls_errors), 0.0, "{metrics}");

    let (metrics, log) = until(&without, |m, _| metric(m, tls_errors) >= 1.0).await;
    assert!(metric(&metrics, tls_errors) >= 1.0, "{metrics}\n{log}");
    assert_eq!(metric(&metrics, connected), 0.0);
    assert!(
        log.contains("--mqtt-client-cert"),
        "the refusal says to give a client certificate:\n{log}"
    );

    let (metrics, log) = until(&foreign, |m, _| metric(m, tls_errors) >= 1.0).await;
    assert!(metric(&metrics, tls_errors) >= 1.0, "{metrics}\n{log}");
    let says = format!(
        "TLS: the broker's certificate is not signed by the CA in --mqtt-ca {}",
        other.ca().display()
    );
    assert!(log.contains(&says), "{says:?} not in:\n{log}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_tls_and_credential_flags_stop_the_start_saying_what_to_change() {
    let temp = tempfile::tempdir().unwrap();
    let notes = temp.path().join("notes.txt");
    std::fs::write(&notes, "not a certificate\n").unwrap();
    let missing = temp.path().join("missing.pem");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "--mqtt-url=mqtts://127.0.0.1:8883".into(),
                format!("--mqtt-ca={}", notes.display()),
            ],
            "no PEM certificate",
        ),
        (
            vec![
                "--mqtt-url=mqtts://127.0.0.1:8883".into(),
                format!("--mqtt-ca={}", missing.display()),
            ],
            "cannot read it",
        ),
        (
            vec![
                "--mqtt-url=mqtt://127.0.0.1:1883".into(),
                format!("--mqtt-ca={}", notes.display()),
            ],
            "use mqtts://",
        ),
        (
            vec!["--mqtt-url=mqtt://weld:hunter2@127.0.0.1".into()],
            "WELDVISION_MQTT_PASSWORD",
        ),
        (
            vec![
                "--mqtt-url=mqtts://127.0.0.1".into(),
                format!("--mqtt-client-cert={}", notes.display()),
            ],
            "add --mqtt-client-key",
        ),
    ];
    let mut cases = cases;
    if openssl() {
        // A key that is not the certificate's.
        let pki = Pki::new(temp.path(), "plant-ca");
        let (cert, _) = pki.issue("a", "/CN=a", "extendedKeyUsage=clientAuth");
        let (_, other_key) = pki.issue("b", "/CN=b", "extendedKeyUsage=clientAuth");
        cases.push((
            vec![
                "--mqtt-url=mqtts://127.0.0.1".into(),
                format!("--mqtt-ca={}", pki.ca().display()),
                format!("--mqtt-client-cert={}", cert.display()),
                format!("--mqtt-client-key={}", other_key.display()),
            ],
            "does not go with --mqtt-client-cert",
        ));
    }
    for (args, says) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_weldvision"))
            .arg("serve")
            .arg("--addr=127.0.0.1:0")
            .arg("--data")
            .arg(temp.path().join("data"))
            .args(&args)
            .env("RUST_LOG", "warn")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {says:?} not in {stderr}");
        assert!(
            !stderr.contains("panicked") && !stderr.contains("hunter2"),
            "{stderr}"
        );
        if args[0].contains("mqtts") && args.len() > 1 {
            assert!(stderr.contains("--mqtt-"), "names the flag: {stderr}");
        }
    }
}
