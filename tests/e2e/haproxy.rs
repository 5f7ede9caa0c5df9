//! A private HAProxy (Debian's) in front of replicas of the binary, for the tests that need a
//! real load balancer: its config (round robin, health checks on `/readyz`, `X-Forwarded-For`,
//! `X-Replica` naming the server that answered), log and ports in a temporary folder, its
//! servers' states from its statistics. Owns the process; killed on drop.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// Debian's HAProxy, or why the test cannot run (a failure under CI: scripts/test installs it).
pub(crate) fn haproxy() -> Option<PathBuf> {
    let bin = PathBuf::from("/usr/sbin/haproxy");
    if bin.exists() {
        return Some(bin);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "haproxy is not installed and CI is set: scripts/test installs it"
    );
    eprintln!("SKIPPED deployment e2e: haproxy is not installed (apt-get install haproxy)");
    None
}

/// An HAProxy of our own in front of the replicas: its config, log and ports in a temporary
/// folder; killed on drop.
pub(crate) struct Haproxy {
    child: Child,
    pub(crate) port: u16,
    stats_port: u16,
    log: PathBuf,
    _dir: tempfile::TempDir,
}

impl Haproxy {
    /// Starts it over `replicas` (name, base URL) and waits until it has checked every one UP.
    pub(crate) fn start(bin: &Path, replicas: &[(&str, &str)]) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let (port, stats_port) = (crate::harness::free_port(), crate::harness::free_port());
        let servers: String = replicas
            .iter()
            .map(|(name, url)| {
                format!(
                    "    server {name} {} check\n",
                    url.trim_start_matches("http://")
                )
            })
            .collect();
        let conf = dir.path().join("haproxy.cfg");
        std::fs::write(
            &conf,
            format!(
                "global\n    maxconn 512\n\n\
                 defaults\n    mode http\n    timeout connect 2s\n    timeout client 30s\n    \
                 timeout server 30s\n    timeout tunnel 60s\n    option forwardfor\n    \
                 retries 3\n    option redispatch 1\n\n\
                 frontend weldvision\n    bind 127.0.0.1:{port}\n    default_backend replicas\n\n\
                 backend replicas\n    balance roundrobin\n    option httpchk GET /readyz\n    \
                 http-check expect status 200\n    default-server inter 250ms fall 1 rise 2\n    \
                 http-response set-header X-Replica %s\n{servers}\n\
                 listen stats\n    bind 127.0.0.1:{stats_port}\n    stats enable\n    \
                 stats uri /stats\n"
            ),
        )
        .unwrap();
        let log = dir.path().join("haproxy.log");
        let child = Command::new(bin)
            .arg("-db")
            .arg("-f")
            .arg(&conf)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .expect("start haproxy");
        let mut proxy = Self {
            child,
            port,
            stats_port,
            log,
            _dir: dir,
        };
        let up = crate::harness::poll(Duration::from_secs(30), Duration::from_millis(50), || {
            if let Ok(Some(status)) = proxy.child.try_wait() {
                panic!("haproxy exited ({status}): {}", proxy.said());
            }
            let states = proxy.states_blocking();
            if states.len() == replicas.len() && states.values().all(|s| s == "UP") {
                Ok(())
            } else {
                Err(states)
            }
        });
        if let Err(states) = up {
            panic!(
                "haproxy did not check every replica UP within 30 s: {states:?}; {}",
                proxy.said()
            );
        }
        proxy
    }

    pub(crate) fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    pub(crate) fn ws_url(&self) -> String {
        format!("ws://127.0.0.1:{}/v1/stream", self.port)
    }

    fn stats_url(&self) -> String {
        format!("http://127.0.0.1:{}/stats;csv", self.stats_port)
    }

    /// What HAProxy wrote on stderr (its server state changes among it).
    pub(crate) fn said(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    fn states_blocking(&self) -> BTreeMap<String, String> {
        reqwest::blocking::get(self.stats_url())
            .and_then(|r| r.text())
            .map(|csv| server_states(&csv))
            .unwrap_or_default()
    }

    /// Each backend server's status in HAProxy's statistics (`UP`, `DOWN`, ...).
    pub(crate) async fn states(&self) -> BTreeMap<String, String> {
        match reqwest::get(self.stats_url()).await {
            Ok(r) => server_states(&r.text().await.unwrap_or_default()),
            Err(_) => BTreeMap::new(),
        }
    }
}

impl Drop for Haproxy {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The servers of the `replicas` backend and their status, from HAProxy's CSV statistics.
fn server_states(csv: &str) -> BTreeMap<String, String> {
    let mut lines = csv.lines();
    let Some(header) = lines.next() else {
        return BTreeMap::new();
    };
    let columns: Vec<&str> = header.trim_start_matches("# ").split(',').collect();
    let at = |name: &str| columns.iter().position(|c| *c == name);
    let (Some(px), Some(sv), Some(st)) = (at("pxname"), at("svname"), at("status")) else {
        return BTreeMap::new();
    };
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f.len() > st && f[px] == "replicas" && f[sv] != "BACKEND")
        .map(|f| (f[sv].to_string(), f[st].to_string()))
        .collect()
}
