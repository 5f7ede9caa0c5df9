//! The Kubernetes manifests in docker/k8s, checked offline against the real `weldvision` binary:
//! every YAML document parses with the kind and apiVersion its file is for, labels and selectors
//! agree across Deployment, Service, PodDisruptionBudget and HorizontalPodAutoscaler, probes and
//! ports line up, every flag and env var the Deployment gives is one `weldvision serve --help`
//! lists, the binary started with the Deployment's arguments answers /readyz and /healthz, and the
//! preStop hook waits for an open stream. Owns these checks only: the manifests are docker/k8s's,
//! what the service does is tests/e2e's.
//!
//! Each check is a function returning the problems it finds, so that one test can break a copy
//! of the manifests one way at a time and see the right check report it.

use std::collections::{BTreeMap, BTreeSet};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::LazyLock;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;
use serde_yaml::Value;
use tokio_tungstenite::tungstenite::Message;

const BIN: &str = env!("CARGO_BIN_EXE_weldvision");

/// The files of docker/k8s and what each must hold (apiVersion, kind), one document each.
const EXPECTED: &[(&str, &str, &str)] = &[
    ("deployment.yaml", "apps/v1", "Deployment"),
    ("service.yaml", "v1", "Service"),
    ("hpa.yaml", "autoscaling/v2", "HorizontalPodAutoscaler"),
    ("pdb.yaml", "policy/v1", "PodDisruptionBudget"),
    ("secret.example.yaml", "v1", "Secret"),
    (
        "kustomization.yaml",
        "kustomize.config.k8s.io/v1beta1",
        "Kustomization",
    ),
];

/// Files of docker/k8s that `kubectl apply -k` must not apply.
const NOT_APPLIED: &[&str] = &["kustomization.yaml", "secret.example.yaml"];

const SIZING_COMMENT: &str = r#"# sized in PERFORMANCE.md, "Sizing""#;

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

fn read(path: &str) -> String {
    std::fs::read_to_string(repo(path)).unwrap_or_else(|e| panic!("reading {path}: {e}"))
}

// ---------------------------------------------------------------------------------------------
// Loading

#[derive(Clone)]
struct Doc {
    file: String,
    value: Value,
}

/// Every document of every YAML file in docker/k8s, with the raw texts.
#[derive(Clone)]
struct Manifests {
    docs: Vec<Doc>,
    texts: BTreeMap<String, String>,
}

static MANIFESTS: LazyLock<Manifests> = LazyLock::new(load);

fn load() -> Manifests {
    let dir = repo("docker/k8s");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|f| f.ends_with(".yaml") || f.ends_with(".yml"))
        .collect();
    files.sort();
    let mut docs = vec![];
    let mut texts = BTreeMap::new();
    for file in files {
        let text = std::fs::read_to_string(dir.join(&file)).unwrap();
        for de in serde_yaml::Deserializer::from_str(&text) {
            let value = Value::deserialize(de).unwrap_or_else(|e| panic!("docker/k8s/{file}: {e}"));
            if !value.is_null() {
                docs.push(Doc {
                    file: file.clone(),
                    value,
                });
            }
        }
        texts.insert(file, text);
    }
    Manifests { docs, texts }
}

impl Manifests {
    fn of_kind(&self, kind: &str) -> Vec<&Value> {
        self.docs
            .iter()
            .filter(|d| d.value["kind"].as_str() == Some(kind))
            .map(|d| &d.value)
            .collect()
    }

    /// The one document of `kind` (kinds() reports when there is not exactly one).
    fn one(&self, kind: &str) -> &Value {
        let all = self.of_kind(kind);
        assert_eq!(all.len(), 1, "exactly one {kind} in docker/k8s");
        all[0]
    }

    fn one_mut(&mut self, kind: &str) -> &mut Value {
        self.docs
            .iter_mut()
            .find(|d| d.value["kind"].as_str() == Some(kind))
            .map(|d| &mut d.value)
            .unwrap_or_else(|| panic!("no {kind}"))
    }

    fn deployment(&self) -> &Value {
        self.one("Deployment")
    }

    /// The pod's one container.
    fn container(&self) -> &Value {
        &self.deployment()["spec"]["template"]["spec"]["containers"][0]
    }

    fn container_mut(&mut self) -> &mut Value {
        &mut self.one_mut("Deployment")["spec"]["template"]["spec"]["containers"][0]
    }

    /// (name, number) of each declared container port.
    fn container_ports(&self) -> Vec<(Option<String>, u64)> {
        seq(&self.container()["ports"])
            .iter()
            .filter_map(|p| {
                Some((
                    p["name"].as_str().map(str::to_string),
                    p["containerPort"].as_u64()?,
                ))
            })
            .collect()
    }

    /// The container port a probe's or Service's port means: a name or a number that is
    /// declared; None when it names nothing declared.
    fn resolve_port(&self, port: &Value) -> Option<u64> {
        let ports = self.container_ports();
        match port {
            Value::String(name) => ports
                .iter()
                .find(|(n, _)| n.as_deref() == Some(name.as_str()))
                .map(|(_, p)| *p),
            Value::Number(n) => ports
                .iter()
                .find(|(_, p)| Some(*p) == n.as_u64())
                .map(|(_, p)| *p),
            _ => None,
        }
    }

    /// The example Secret's value of `key` (stringData, or base64 data).
    fn secret_value(&self, secret: &str, key: &str) -> Option<String> {
        let s = self
            .of_kind("Secret")
            .into_iter()
            .find(|s| s["metadata"]["name"].as_str() == Some(secret))?;
        if let Some(v) = s["stringData"][key].as_str() {
            return Some(v.to_string());
        }
        use base64::Engine;
        let b = s["data"][key].as_str()?;
        let bytes = base64::engine::general_purpose::STANDARD.decode(b).ok()?;
        String::from_utf8(bytes).ok()
    }
}

fn seq(v: &Value) -> &[Value] {
    v.as_sequence().map(Vec::as_slice).unwrap_or(&[])
}

fn strings(v: &Value) -> Vec<String> {
    seq(v)
        .iter()
        .map(|s| match s {
            Value::String(s) => s.clone(),
            other => serde_yaml::to_string(other).unwrap().trim().to_string(),
        })
        .collect()
}

/// A label map as sorted pairs (empty when it is not a map of strings).
fn labels(v: &Value) -> BTreeMap<String, String> {
    v.as_mapping()
        .map(|m| {
            m.iter()
                .filter_map(|(k, v)| Some((k.as_str()?.to_string(), v.as_str()?.to_string())))
                .collect()
        })
        .unwrap_or_default()
}

// ---------------------------------------------------------------------------------------------
// What the image and the binary say

/// The Dockerfile's EXPOSEd port and ENTRYPOINT.
struct Dockerfile {
    expose: u64,
    entrypoint: Vec<String>,
}

static DOCKERFILE: LazyLock<Dockerfile> = LazyLock::new(|| {
    let text = read("docker/Dockerfile");
    let last_stage = text.rsplit("\nFROM ").next().unwrap();
    let expose = last_stage
        .lines()
        .find_map(|l| l.strip_prefix("EXPOSE "))
        .and_then(|p| p.trim().split('/').next()?.parse().ok())
        .expect("the Dockerfile EXPOSEs one port");
    let entrypoint = last_stage
        .lines()
        .find_map(|l| l.strip_prefix("ENTRYPOINT "))
        .map(|e| serde_json::from_str(e.trim()).expect("ENTRYPOINT in exec form"))
        .expect("the Dockerfile has an ENTRYPOINT");
    Dockerfile { expose, entrypoint }
});

/// The flags and env vars of `weldvision serve`, read from its `--help`.
struct Help {
    /// Long flag → whether it takes a value (`--addr <ADDR>`) or is a switch.
    flags: BTreeMap<String, bool>,
    /// `[env: NAME=…]` (or `[env: NAME]` for hidden values) of every option.
    envs: BTreeSet<String>,
}

static HELP: LazyLock<Help> = LazyLock::new(|| {
    let out = Command::new(BIN)
        .args(["serve", "--help"])
        .output()
        .expect("run weldvision serve --help");
    assert!(out.status.success(), "weldvision serve --help failed");
    let help = parse_help(&String::from_utf8(out.stdout).unwrap());
    assert!(
        help.flags.contains_key("--addr") && help.envs.contains("DATABASE_URL"),
        "the help was read: {:?} {:?}",
        help.flags,
        help.envs
    );
    help
});

fn parse_help(text: &str) -> Help {
    let mut flags = BTreeMap::new();
    let mut envs = BTreeSet::new();
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with('-') {
            let words: Vec<&str> = t.split_whitespace().collect();
            if let Some(i) = words.iter().position(|w| w.starts_with("--")) {
                let flag = words[i].trim_end_matches(',').to_string();
                let takes_value = words.get(i + 1).is_some_and(|w| w.starts_with('<'));
                flags.insert(flag, takes_value);
            }
        }
        let mut rest = line;
        while let Some(at) = rest.find("[env: ") {
            rest = &rest[at + 6..];
            let end = rest.find(['=', ']']).unwrap_or(rest.len());
            envs.insert(rest[..end].trim().to_string());
        }
    }
    Help { flags, envs }
}

// ---------------------------------------------------------------------------------------------
// The container's command line

/// The container's whole command: `command` (or the image's ENTRYPOINT) and `args`.
fn argv(m: &Manifests) -> Vec<String> {
    let c = m.container();
    let mut argv = if c["command"].is_null() {
        DOCKERFILE.entrypoint.clone()
    } else {
        strings(&c["command"])
    };
    argv.extend(strings(&c["args"]));
    argv
}

/// `weldvision serve` then its options as (flag, value), checked against the help: a known
/// flag, a value exactly when it takes one, no stray words.
fn serve_options(
    argv: &[String],
    help: &Help,
) -> Result<Vec<(String, Option<String>)>, Vec<String>> {
    let mut problems = vec![];
    let binary = DOCKERFILE
        .entrypoint
        .first()
        .map(String::as_str)
        .unwrap_or("weldvision");
    if argv.first().map(String::as_str) != Some(binary) {
        problems.push(format!(
            "the command must start with the image's binary {binary:?}, not {:?}",
            argv.first()
        ));
    }
    if argv.get(1).map(String::as_str) != Some("serve") {
        problems.push(format!(
            "the subcommand must be `serve`, not {:?}",
            argv.get(1)
        ));
    }
    let mut options = vec![];
    let mut words = argv.iter().skip(2);
    while let Some(word) = words.next() {
        if !word.starts_with("--") {
            problems.push(format!(
                "{word:?} is not a --flag (serve takes no positional arguments)"
            ));
            continue;
        }
        let (flag, inline) = match word.split_once('=') {
            Some((f, v)) => (f.to_string(), Some(v.to_string())),
            None => (word.clone(), None),
        };
        match help.flags.get(&flag) {
            None => problems.push(format!("{flag} is not a flag of `weldvision serve --help`")),
            Some(true) => {
                let value = inline.or_else(|| words.next().cloned());
                if value.is_none() {
                    problems.push(format!("{flag} needs a value"));
                }
                options.push((flag, value));
            }
            Some(false) => {
                if inline.is_some() {
                    problems.push(format!("{flag} is a switch and takes no value: {word:?}"));
                }
                options.push((flag, None));
            }
        }
    }
    if problems.is_empty() {
        Ok(options)
    } else {
        Err(problems)
    }
}

fn option<'a>(options: &'a [(String, Option<String>)], flag: &str) -> Option<&'a str> {
    options
        .iter()
        .find(|(f, _)| f == flag)
        .and_then(|(_, v)| v.as_deref())
}

// ---------------------------------------------------------------------------------------------
// The checks: each returns the problems it finds

/// Every document's apiVersion and kind are the ones its file is for, each kind once.
fn check_kinds(m: &Manifests) -> Vec<String> {
    let mut problems = vec![];
    for file in m.texts.keys() {
        if !EXPECTED.iter().any(|(f, ..)| f == file) {
            problems.push(format!(
                "docker/k8s/{file} is not one the test knows: add it to EXPECTED"
            ));
        }
    }
    for (file, api, kind) in EXPECTED {
        let docs: Vec<&Doc> = m.docs.iter().filter(|d| d.file == *file).collect();
        if docs.len() != 1 {
            problems.push(format!(
                "{file}: {} documents, expected one {kind}",
                docs.len()
            ));
        }
        for d in docs {
            let (a, k) = (d.value["apiVersion"].as_str(), d.value["kind"].as_str());
            if (a, k) != (Some(*api), Some(*kind)) {
                problems.push(format!("{file}: {a:?} {k:?}, expected {api} {kind}"));
            }
            if *kind != "Kustomization" && d.value["metadata"]["name"].as_str().is_none() {
                problems.push(format!("{file}: no metadata.name"));
            }
        }
        let all = m.of_kind(kind).len();
        if all != 1 {
            problems.push(format!(
                "{all} documents of kind {kind} in docker/k8s, expected one"
            ));
        }
    }
    problems
}

/// The kustomization applies every manifest but itself and the example Secret, and rewrites the
/// Deployment's image.
fn check_kustomization(m: &Manifests) -> Vec<String> {
    let mut problems = vec![];
    let k = m.one("Kustomization");
    let listed: BTreeSet<String> = strings(&k["resources"]).into_iter().collect();
    let wanted: BTreeSet<String> = m
        .texts
        .keys()
        .filter(|f| !NOT_APPLIED.contains(&f.as_str()))
        .cloned()
        .collect();
    if listed != wanted {
        problems.push(format!(
            "kustomization resources {listed:?}, expected {wanted:?} (every manifest but {NOT_APPLIED:?})"
        ));
    }
    let image = m.container()["image"].as_str().unwrap_or_default();
    let name = image.rsplit_once(':').map_or(image, |(n, _)| n);
    if !seq(&k["images"])
        .iter()
        .any(|i| i["name"].as_str() == Some(name))
    {
        problems.push(format!(
            "kustomization images[] does not name the Deployment's image {name:?}"
        ));
    }
    problems
}

/// The image is the one docker/Dockerfile builds for compose's `weldvision` service.
fn check_image(m: &Manifests) -> Vec<String> {
    let mut problems = vec![];
    let compose: Value = serde_yaml::from_str(&read("docker/compose.yaml")).unwrap();
    let service = &compose["services"]["weldvision"];
    if service["build"]["dockerfile"].as_str() != Some("docker/Dockerfile") {
        problems.push("compose's weldvision service is not built from docker/Dockerfile".into());
    }
    let image = m.container()["image"].as_str().unwrap_or_default();
    let base = image.rsplit('/').next().unwrap_or_default();
    let base = base.split(['@', ':']).next().unwrap_or_default();
    if base != "weldvision" {
        problems.push(format!(
            "the container's image {image:?} is not weldvision[:TAG]"
        ));
    }
    problems
}

/// Deployment selector ↔ pod labels ↔ Service selector ↔ PDB selector ↔ HPA target.
fn check_selectors(m: &Manifests) -> Vec<String> {
    let mut problems = vec![];
    let d = m.deployment();
    let name = d["metadata"]["name"].as_str().unwrap_or_default();
    if name != "weldvision" {
        problems.push(format!("the Deployment is {name:?}, not weldvision"));
    }
    let selector = labels(&d["spec"]["selector"]["matchLabels"]);
    let pod = labels(&d["spec"]["template"]["metadata"]["labels"]);
    if selector.is_empty() {
        problems.push("the Deployment has no spec.selector.matchLabels".into());
    }
    if !d["spec"]["selector"]["matchExpressions"].is_null() {
        problems
            .push("the Deployment's selector has matchExpressions: use matchLabels only".into());
    }
    for (k, v) in &selector {
        if pod.get(k) != Some(v) {
            problems.push(format!("pod template labels lack the selector's {k}={v}"));
        }
    }
    let service = labels(&m.one("Service")["spec"]["selector"]);
    if service != selector {
        problems.push(format!(
            "Service selector {service:?} is not the Deployment's {selector:?}"
        ));
    }
    let pdb = m.one("PodDisruptionBudget");
    let pdb_selector = labels(&pdb["spec"]["selector"]["matchLabels"]);
    if pdb_selector != selector {
        problems.push(format!(
            "PDB selector {pdb_selector:?} is not the Deployment's {selector:?}"
        ));
    }
    if pdb["spec"]["minAvailable"].as_u64() != Some(1) {
        problems.push(format!(
            "PDB minAvailable is {:?}, expected 1",
            pdb["spec"]["minAvailable"]
        ));
    }
    let target = &m.one("HorizontalPodAutoscaler")["spec"]["scaleTargetRef"];
    let got = (
        target["apiVersion"].as_str(),
        target["kind"].as_str(),
        target["name"].as_str(),
    );
    if got != (Some("apps/v1"), Some("Deployment"), Some(name)) {
        problems.push(format!(
            "HPA scaleTargetRef {got:?} is not apps/v1 Deployment {name}"
        ));
    }
    problems
}

/// The HPA: CPU at 70 %, 2 to 10 replicas, a scale-down window; the Deployment leaves the
/// count to it.
fn check_autoscaling(m: &Manifests) -> Vec<String> {
    let mut problems = vec![];
    let spec = &m.one("HorizontalPodAutoscaler")["spec"];
    if (spec["minReplicas"].as_u64(), spec["maxReplicas"].as_u64()) != (Some(2), Some(10)) {
        problems.push(format!(
            "HPA replicas {:?}..{:?}, expected 2..10",
            spec["minReplicas"], spec["maxReplicas"]
        ));
    }
    let cpu = seq(&spec["metrics"]).iter().any(|metric| {
        let r = &metric["resource"];
        metric["type"].as_str() == Some("Resource")
            && r["name"].as_str() == Some("cpu")
            && r["target"]["type"].as_str() == Some("Utilization")
            && r["target"]["averageUtilization"].as_u64() == Some(70)
    });
    if !cpu || seq(&spec["metrics"]).len() != 1 {
        problems.push("HPA metrics must be the one Resource cpu Utilization 70".into());
    }
    let window = spec["behavior"]["scaleDown"]["stabilizationWindowSeconds"].as_u64();
    if window.unwrap_or(0) < 300 {
        problems.push(format!(
            "HPA scaleDown stabilizationWindowSeconds {window:?}, expected >= 300"
        ));
    }
    if !m.deployment()["spec"]["replicas"].is_null() {
        problems.push("the Deployment sets spec.replicas: the HPA owns the count".into());
    }
    problems
}

/// Probes on /readyz and /healthz at a declared port; the Service maps 80 to the named port the
/// Dockerfile EXPOSEs.
fn check_probes_and_ports(m: &Manifests) -> Vec<String> {
    let mut problems = vec![];
    let containers = seq(&m.deployment()["spec"]["template"]["spec"]["containers"]).len();
    if containers != 1 {
        problems.push(format!("{containers} containers, expected one"));
    }
    let c = m.container();
    let ports = m.container_ports();
    let named = ports
        .iter()
        .find(|(_, p)| *p == DOCKERFILE.expose)
        .and_then(|(n, _)| n.clone());
    if named.is_none() {
        problems.push(format!(
            "no named containerPort {} (the Dockerfile's EXPOSE): {ports:?}",
            DOCKERFILE.expose
        ));
    }
    for (probe, paths) in [
        ("readinessProbe", &["/readyz"][..]),
        ("livenessProbe", &["/healthz"][..]),
        ("startupProbe", &["/healthz", "/readyz"][..]),
    ] {
        let get = &c[probe]["httpGet"];
        if c[probe].is_null() && probe == "startupProbe" {
            continue;
        }
        let path = get["path"].as_str().unwrap_or_default();
        if !paths.contains(&path) {
            problems.push(format!(
                "{probe} httpGet path {path:?}, expected one of {paths:?}"
            ));
        }
        match m.resolve_port(&get["port"]) {
            None => problems.push(format!(
                "{probe} port {:?} is not a declared containerPort {ports:?}",
                get["port"]
            )),
            Some(p) if p != DOCKERFILE.expose => problems.push(format!(
                "{probe} port {p} is not the port the service listens on ({})",
                DOCKERFILE.expose
            )),
            Some(_) => {}
        }
    }
    let service = &m.one("Service")["spec"];
    if service["type"].as_str().unwrap_or("ClusterIP") != "ClusterIP" {
        problems.push(format!(
            "Service type {:?}, expected ClusterIP",
            service["type"]
        ));
    }
    let sp = seq(&service["ports"]);
    if sp.len() != 1 {
        problems.push(format!("Service has {} ports, expected one", sp.len()));
    }
    for p in sp {
        if p["port"].as_u64() != Some(80) {
            problems.push(format!("Service port {:?}, expected 80", p["port"]));
        }
        let target = &p["targetPort"];
        if target.as_str().is_none() || target.as_str() != named.as_deref() {
            problems.push(format!(
                "Service targetPort {target:?} must name the container port {named:?}"
            ));
        }
    }
    problems
}

/// Requests, limits, the sizing comment, and a grace period that lets streams finish.
fn check_resources(m: &Manifests) -> Vec<String> {
    let mut problems = vec![];
    let r = &m.container()["resources"];
    for (path, v, want) in [
        ("requests.cpu", &r["requests"]["cpu"], "1500m"),
        ("requests.memory", &r["requests"]["memory"], "256Mi"),
        ("limits.memory", &r["limits"]["memory"], "512Mi"),
    ] {
        if v.as_str() != Some(want) {
            problems.push(format!("resources.{path} is {v:?}, expected {want:?}"));
        }
    }
    let text = m
        .texts
        .get("deployment.yaml")
        .map(String::as_str)
        .unwrap_or_default();
    if !text.lines().any(|l| l.trim() == SIZING_COMMENT) {
        problems.push(format!(
            "deployment.yaml lacks the comment {SIZING_COMMENT}"
        ));
    }
    let grace =
        m.deployment()["spec"]["template"]["spec"]["terminationGracePeriodSeconds"].as_u64();
    if grace.unwrap_or(30) < 300 {
        problems.push(format!(
            "terminationGracePeriodSeconds {grace:?}: streams need minutes to finish (>= 300)"
        ));
    }
    problems
}

/// The command is `weldvision serve` with real flags: listening on 0.0.0.0 at the container
/// port, the data dir on a mounted volume, images in the shared database.
fn check_flags(m: &Manifests, help: &Help) -> Vec<String> {
    let options = match serve_options(&argv(m), help) {
        Ok(o) => o,
        Err(problems) => return problems,
    };
    let mut problems = vec![];
    match option(&options, "--addr").and_then(|a| a.rsplit_once(':')) {
        Some((host, port)) => {
            if host != "0.0.0.0" {
                problems.push(format!("--addr listens on {host}, expected 0.0.0.0"));
            }
            let declared: Vec<u64> = m.container_ports().iter().map(|(_, p)| *p).collect();
            let port: Option<u64> = port.parse().ok();
            if port != Some(DOCKERFILE.expose) || !declared.contains(&DOCKERFILE.expose) {
                problems.push(format!(
                    "--addr port {port:?} must be the Dockerfile's EXPOSE {} and a containerPort {declared:?}",
                    DOCKERFILE.expose
                ));
            }
        }
        None => problems.push("no --addr HOST:PORT in the container's args".into()),
    }
    let spec = &m.deployment()["spec"]["template"]["spec"];
    let volumes: BTreeSet<&str> = seq(&spec["volumes"])
        .iter()
        .filter_map(|v| v["name"].as_str())
        .collect();
    let mounts: Vec<(&str, &str)> = seq(&m.container()["volumeMounts"])
        .iter()
        .filter_map(|v| Some((v["name"].as_str()?, v["mountPath"].as_str()?)))
        .collect();
    for (name, path) in &mounts {
        if !volumes.contains(name) {
            problems.push(format!("volumeMount {name} ({path}) has no volume"));
        }
    }
    match option(&options, "--data") {
        Some(data)
            if mounts
                .iter()
                .any(|(_, p)| p.trim_end_matches('/') == data.trim_end_matches('/')) => {}
        other => problems.push(format!(
            "--data {other:?} is not a mounted volume's path {mounts:?}"
        )),
    }
    let in_db_env = seq(&m.container()["env"]).iter().any(|e| {
        e["name"].as_str() == Some("WELDVISION_IMAGES_IN_DB") && e["value"].as_str() == Some("true")
    });
    if !options.iter().any(|(f, _)| f == "--images-in-db") && !in_db_env {
        problems.push(
            "replicas need --images-in-db (calibration images in the shared database)".into(),
        );
    }
    if options.iter().any(|(f, _)| f == "--database-url") {
        problems.push("--database-url on the command line: the URL (and its password) belongs in the Secret, as DATABASE_URL".into());
    }
    problems
}

/// Every env var the container sets is one the binary reads.
fn check_env_names(m: &Manifests, help: &Help) -> Vec<String> {
    let mut problems = vec![];
    let c = m.container();
    if !c["envFrom"].is_null() {
        problems.push("envFrom hides which variables are set: list them under env".into());
    }
    for e in seq(&c["env"]) {
        let name = e["name"].as_str().unwrap_or_default();
        if !help.envs.contains(name) {
            problems.push(format!(
                "env {name:?} is not read by `weldvision serve` (its --help lists {:?})",
                help.envs
            ));
        }
    }
    problems
}

/// The store URL and the tokens come from the Secret the example shows; the example is marked
/// as one and names a PostgreSQL every replica shares.
fn check_secret(m: &Manifests) -> Vec<String> {
    let mut problems = vec![];
    let example = m.one("Secret");
    let secret_name = example["metadata"]["name"].as_str().unwrap_or_default();
    let text = m
        .texts
        .get("secret.example.yaml")
        .map(String::as_str)
        .unwrap_or_default();
    if !text.lines().next().unwrap_or_default().contains("EXAMPLE") {
        problems.push(
            "secret.example.yaml must say EXAMPLE on its first line: its values are placeholders"
                .into(),
        );
    }
    let mut from_secret = BTreeMap::new();
    for e in seq(&m.container()["env"]) {
        let name = e["name"].as_str().unwrap_or_default().to_string();
        let r = &e["valueFrom"]["secretKeyRef"];
        if r.is_null() {
            continue;
        }
        let (sname, key) = (
            r["name"].as_str().unwrap_or_default(),
            r["key"].as_str().unwrap_or_default(),
        );
        if sname != secret_name {
            problems.push(format!(
                "env {name} reads Secret {sname:?}, the example is {secret_name:?}"
            ));
        }
        match m.secret_value(sname, key) {
            Some(v) => {
                from_secret.insert(name, v);
            }
            None => problems.push(format!("env {name}: the example Secret has no key {key:?}")),
        }
    }
    match from_secret.get("DATABASE_URL") {
        Some(url) if url.starts_with("postgres://") || url.starts_with("postgresql://") => {}
        Some(url) => problems.push(format!(
            "DATABASE_URL {url:?} is not PostgreSQL: replicas must share one store"
        )),
        None => {
            problems.push("DATABASE_URL must come from the Secret (valueFrom.secretKeyRef)".into())
        }
    }
    if !from_secret.contains_key("WELDVISION_TOKENS") {
        problems.push("WELDVISION_TOKENS must come from the Secret: the binary refuses 0.0.0.0 without tokens".into());
    }
    problems
}

/// The preStop hook asks this pod's own port, for metrics the binary has (checked running).
fn check_prestop(m: &Manifests) -> Vec<String> {
    let mut problems = vec![];
    let command = strings(&m.container()["lifecycle"]["preStop"]["exec"]["command"]);
    if command.is_empty() {
        return vec!["no lifecycle.preStop.exec.command: SIGTERM does not wait for streams".into()];
    }
    let script = command.join(" ");
    let local = format!("127.0.0.1:{}/", DOCKERFILE.expose);
    if !script.contains(&local) {
        problems.push(format!("the preStop hook does not ask {local}: {script:?}"));
    }
    if prestop_metrics(m).is_empty() {
        problems.push(format!(
            "the preStop hook names no weldvision_ metric: {script:?}"
        ));
    }
    problems
}

/// The `weldvision_…` metric names the preStop hook reads.
fn prestop_metrics(m: &Manifests) -> BTreeSet<String> {
    let script = strings(&m.container()["lifecycle"]["preStop"]["exec"]["command"]).join(" ");
    script
        .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .filter(|w| w.starts_with("weldvision_"))
        .map(str::to_string)
        .collect()
}

type Check = fn(&Manifests) -> Vec<String>;

/// Every check by name.
const CHECKS: &[(&str, Check)] = &[
    ("kinds", check_kinds),
    ("kustomization", check_kustomization),
    ("image", check_image),
    ("selectors", check_selectors),
    ("autoscaling", check_autoscaling),
    ("probes_and_ports", check_probes_and_ports),
    ("resources", check_resources),
    ("flags", |m| check_flags(m, &HELP)),
    ("env_names", |m| check_env_names(m, &HELP)),
    ("secret", check_secret),
    ("prestop", check_prestop),
];

fn assert_clean(name: &str, problems: Vec<String>) {
    assert!(problems.is_empty(), "{name}:\n  {}", problems.join("\n  "));
}

// ---------------------------------------------------------------------------------------------
// The static tests

#[test]
fn every_document_has_its_files_kind_and_api_version() {
    assert_clean("kinds", check_kinds(&MANIFESTS));
    assert_clean("kustomization", check_kustomization(&MANIFESTS));
    assert_clean("image", check_image(&MANIFESTS));
}

#[test]
fn selectors_and_labels_agree() {
    assert_clean("selectors", check_selectors(&MANIFESTS));
    assert_clean("autoscaling", check_autoscaling(&MANIFESTS));
}

#[test]
fn probes_and_the_service_use_the_declared_container_port() {
    assert_clean("probes_and_ports", check_probes_and_ports(&MANIFESTS));
    assert_clean("resources", check_resources(&MANIFESTS));
}

#[test]
fn every_flag_and_env_var_is_one_the_binary_has() {
    assert_clean("flags", check_flags(&MANIFESTS, &HELP));
    assert_clean("env_names", check_env_names(&MANIFESTS, &HELP));
    assert_clean("secret", check_secret(&MANIFESTS));
    assert_clean("prestop", check_prestop(&MANIFESTS));
}

/// One way to break the manifests per case; the named check must report it (and so these
/// checks can fail), while the untouched manifests pass every check.
#[test]
fn every_check_catches_a_broken_manifest() {
    type Break = fn(&mut Manifests);
    fn set(v: &mut Value, to: &str) {
        *v = serde_yaml::from_str(to).unwrap();
    }
    fn arg(m: &mut Manifests, from: &str, to: &str) {
        let args = m.container_mut()["args"].as_sequence_mut().unwrap();
        let i = args
            .iter()
            .position(|a| a.as_str() == Some(from))
            .unwrap_or_else(|| panic!("no arg {from}"));
        if to.is_empty() {
            args.remove(i);
        } else {
            args[i] = Value::String(to.into());
        }
    }
    fn env_named<'a>(m: &'a mut Manifests, name: &str) -> &'a mut Value {
        m.container_mut()["env"]
            .as_sequence_mut()
            .unwrap()
            .iter_mut()
            .find(|e| e["name"].as_str() == Some(name))
            .unwrap_or_else(|| panic!("no env {name}"))
    }
    let cases: &[(&str, &str, Break)] = &[
        ("kinds", "HPA on autoscaling/v1", |m| {
            set(
                &mut m.one_mut("HorizontalPodAutoscaler")["apiVersion"],
                "autoscaling/v1",
            )
        }),
        ("kinds", "PDB as a Deployment", |m| {
            set(&mut m.one_mut("PodDisruptionBudget")["kind"], "Deployment")
        }),
        ("kustomization", "the example Secret applied", |m| {
            let r = m.one_mut("Kustomization")["resources"]
                .as_sequence_mut()
                .unwrap();
            r.push(Value::String("secret.example.yaml".into()));
        }),
        ("kustomization", "pdb.yaml left out", |m| {
            let r = m.one_mut("Kustomization")["resources"]
                .as_sequence_mut()
                .unwrap();
            r.retain(|f| f.as_str() != Some("pdb.yaml"));
        }),
        ("image", "another image", |m| {
            set(&mut m.container_mut()["image"], "nginx:1.27")
        }),
        ("selectors", "Service selects other pods", |m| {
            set(
                &mut m.one_mut("Service")["spec"]["selector"]["app.kubernetes.io/name"],
                "weld",
            )
        }),
        ("selectors", "pod labels differ from the selector", |m| {
            let d = m.one_mut("Deployment");
            set(
                &mut d["spec"]["template"]["metadata"]["labels"]["app.kubernetes.io/name"],
                "x",
            )
        }),
        ("selectors", "PDB selects other pods", |m| {
            let p = m.one_mut("PodDisruptionBudget");
            set(&mut p["spec"]["selector"]["matchLabels"], "{app: other}")
        }),
        ("selectors", "PDB minAvailable 0", |m| {
            set(
                &mut m.one_mut("PodDisruptionBudget")["spec"]["minAvailable"],
                "0",
            )
        }),
        ("selectors", "HPA scales another Deployment", |m| {
            let h = m.one_mut("HorizontalPodAutoscaler");
            set(&mut h["spec"]["scaleTargetRef"]["name"], "weldvision-old")
        }),
        ("selectors", "HPA scales a StatefulSet", |m| {
            let h = m.one_mut("HorizontalPodAutoscaler");
            set(&mut h["spec"]["scaleTargetRef"]["kind"], "StatefulSet")
        }),
        ("autoscaling", "HPA at 90 %", |m| {
            let h = m.one_mut("HorizontalPodAutoscaler");
            set(
                &mut h["spec"]["metrics"][0]["resource"]["target"]["averageUtilization"],
                "90",
            )
        }),
        ("autoscaling", "no scale-down window", |m| {
            let h = m.one_mut("HorizontalPodAutoscaler");
            set(&mut h["spec"]["behavior"], "{}")
        }),
        ("autoscaling", "minReplicas 1", |m| {
            set(
                &mut m.one_mut("HorizontalPodAutoscaler")["spec"]["minReplicas"],
                "1",
            )
        }),
        ("probes_and_ports", "readiness on /ready", |m| {
            set(
                &mut m.container_mut()["readinessProbe"]["httpGet"]["path"],
                "/ready",
            )
        }),
        ("probes_and_ports", "liveness on /readyz", |m| {
            set(
                &mut m.container_mut()["livenessProbe"]["httpGet"]["path"],
                "/readyz",
            )
        }),
        (
            "probes_and_ports",
            "readiness on an undeclared port name",
            |m| {
                set(
                    &mut m.container_mut()["readinessProbe"]["httpGet"]["port"],
                    "web",
                )
            },
        ),
        (
            "probes_and_ports",
            "liveness on an undeclared port number",
            |m| {
                set(
                    &mut m.container_mut()["livenessProbe"]["httpGet"]["port"],
                    "9090",
                )
            },
        ),
        ("probes_and_ports", "Service targetPort by number", |m| {
            set(
                &mut m.one_mut("Service")["spec"]["ports"][0]["targetPort"],
                "8080",
            )
        }),
        (
            "probes_and_ports",
            "Service targetPort names nothing",
            |m| {
                set(
                    &mut m.one_mut("Service")["spec"]["ports"][0]["targetPort"],
                    "web",
                )
            },
        ),
        ("probes_and_ports", "Service on 8080", |m| {
            set(
                &mut m.one_mut("Service")["spec"]["ports"][0]["port"],
                "8080",
            )
        }),
        (
            "probes_and_ports",
            "containerPort not the EXPOSEd one",
            |m| set(&mut m.container_mut()["ports"][0]["containerPort"], "9000"),
        ),
        ("resources", "another CPU request", |m| {
            set(&mut m.container_mut()["resources"]["requests"]["cpu"], "1")
        }),
        ("resources", "no memory limit", |m| {
            set(&mut m.container_mut()["resources"]["limits"], "{}")
        }),
        ("resources", "the default grace period", |m| {
            let d = m.one_mut("Deployment");
            set(
                &mut d["spec"]["template"]["spec"]["terminationGracePeriodSeconds"],
                "30",
            )
        }),
        ("resources", "no sizing comment", |m| {
            let t = m.texts.get_mut("deployment.yaml").unwrap();
            *t = t.replace(SIZING_COMMENT, "# sized by hand");
        }),
        ("flags", "a misspelt flag", |m| {
            arg(m, "--images-in-db", "--images-in-database")
        }),
        ("flags", "a switch given a value", |m| {
            arg(m, "--images-in-db", "--images-in-db=true")
        }),
        ("flags", "another port", |m| {
            arg(m, "--addr=0.0.0.0:8080", "--addr=0.0.0.0:9090")
        }),
        ("flags", "loopback only", |m| {
            arg(m, "--addr=0.0.0.0:8080", "--addr=127.0.0.1:8080")
        }),
        ("flags", "no serve", |m| arg(m, "serve", "")),
        ("flags", "a stray word", |m| {
            arg(m, "--images-in-db", "images-in-db")
        }),
        ("flags", "another binary", |m| {
            set(&mut m.container_mut()["command"], "[weldvisiond]")
        }),
        ("flags", "images on the pod's disk", |m| {
            arg(m, "--images-in-db", "")
        }),
        ("flags", "data dir not mounted", |m| {
            arg(m, "--data=/var/lib/weldvision", "--data=/data")
        }),
        ("flags", "the store URL on the command line", |m| {
            arg(m, "--images-in-db", "--database-url=postgres://u:p@h/db")
        }),
        ("env_names", "an env var the binary does not read", |m| {
            set(
                &mut env_named(m, "WELDVISION_TOKENS")["name"],
                "WELDVISION_TOKEN",
            )
        }),
        ("secret", "the store URL as a literal", |m| {
            set(
                env_named(m, "DATABASE_URL"),
                "{name: DATABASE_URL, value: 'postgres://u:p@h/db'}",
            )
        }),
        ("secret", "a key the Secret lacks", |m| {
            set(
                &mut env_named(m, "DATABASE_URL")["valueFrom"]["secretKeyRef"]["key"],
                "url",
            )
        }),
        ("secret", "another Secret", |m| {
            set(
                &mut env_named(m, "WELDVISION_TOKENS")["valueFrom"]["secretKeyRef"]["name"],
                "wv",
            )
        }),
        ("secret", "the example on SQLite", |m| {
            set(
                &mut m.one_mut("Secret")["stringData"]["database-url"],
                "sqlite:/tmp/x.db",
            )
        }),
        ("secret", "the example not marked as one", |m| {
            let t = m.texts.get_mut("secret.example.yaml").unwrap();
            *t = t.split_once('\n').unwrap().1.to_string();
        }),
        ("prestop", "no preStop", |m| {
            set(&mut m.container_mut()["lifecycle"], "{}")
        }),
        ("prestop", "preStop on another port", |m| {
            let c = m.container_mut()["lifecycle"]["preStop"]["exec"]["command"]
                .as_sequence_mut()
                .unwrap();
            let last = c.last_mut().unwrap();
            *last = Value::String(last.as_str().unwrap().replace(":8080/", ":9090/"));
        }),
    ];
    for (name, run) in CHECKS {
        assert_clean(name, run(&MANIFESTS));
    }
    let mut missed = vec![];
    for (check, what, breaks) in cases {
        let mut m = MANIFESTS.clone();
        breaks(&mut m);
        let (_, run) = CHECKS.iter().find(|(n, _)| n == check).unwrap();
        let found = run(&m);
        if found.is_empty() {
            missed.push(format!("{check} did not catch: {what}"));
        }
    }
    assert!(missed.is_empty(), "{}", missed.join("\n"));
}

// ---------------------------------------------------------------------------------------------
// The real binary with the Deployment's arguments

/// A child process killed when dropped, also when the test fails.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

struct Server {
    child: Killed,
    url: String,
    port: u16,
    log: PathBuf,
    /// The SQLite file given as DATABASE_URL, and the data dir given as --data.
    store: PathBuf,
    data: PathBuf,
    /// A token of the admin role from the example Secret's WELDVISION_TOKENS.
    admin_token: String,
    _dir: tempfile::TempDir,
}

impl Server {
    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    fn at(&self, path: &str) -> String {
        format!("{}{path}", self.url)
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn http() -> reqwest::blocking::Client {
    reqwest::blocking::Client::builder()
        .timeout(Duration::from_secs(10))
        .build()
        .unwrap()
}

/// The container's env, resolved the way the kubelet would from the example Secret.
fn resolved_env(m: &Manifests) -> Vec<(String, String)> {
    seq(&m.container()["env"])
        .iter()
        .map(|e| {
            let name = e["name"].as_str().expect("env name").to_string();
            let value = if let Some(v) = e["value"].as_str() {
                v.to_string()
            } else {
                let r = &e["valueFrom"]["secretKeyRef"];
                let (s, k) = (
                    r["name"].as_str().unwrap_or_default(),
                    r["key"].as_str().unwrap_or_default(),
                );
                m.secret_value(s, k).unwrap_or_else(|| {
                    panic!("env {name}: not a value nor a key of the example Secret")
                })
            };
            (name, value)
        })
        .collect()
}

/// Starts the binary with the Deployment's command, arguments and env; only the store (a
/// temporary SQLite for the Secret's PostgreSQL), the data dir (a temporary one) and the listen
/// address (a free loopback port for 0.0.0.0:8080) are replaced. Waits until /readyz answers.
fn start_as_deployed(m: &Manifests) -> Server {
    let options = serve_options(&argv(m), &HELP).unwrap_or_else(|p| panic!("{}", p.join("\n")));
    let addr = option(&options, "--addr").expect("--addr");
    let (_, manifest_port) = addr.rsplit_once(':').expect("--addr HOST:PORT");
    assert_eq!(
        manifest_port.parse::<u64>().ok(),
        m.resolve_port(&Value::from(DOCKERFILE.expose)),
        "--addr's port is the declared containerPort"
    );
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir(&data).unwrap();
    let store = dir.path().join("store.db");
    let sqlite = format!("sqlite://{}?mode=rwc", store.display());
    let port = free_port();
    let mut cmd = Command::new(BIN);
    cmd.arg("serve");
    for (flag, value) in options {
        let value = match flag.as_str() {
            "--addr" => Some(format!("127.0.0.1:{port}")),
            "--data" => Some(data.display().to_string()),
            "--database-url" => Some(sqlite.clone()),
            _ => value,
        };
        cmd.arg(match value {
            Some(v) => format!("{flag}={v}"),
            None => flag,
        });
    }
    // Only what the manifest sets: none of the binary's variables from the test's environment.
    for name in &HELP.envs {
        cmd.env_remove(name);
    }
    let env = resolved_env(m);
    for (name, value) in &env {
        let value = if name == "DATABASE_URL" {
            assert!(
                value.starts_with("postgres"),
                "the Secret's store is PostgreSQL: {value}"
            );
            sqlite.clone()
        } else {
            value.clone()
        };
        cmd.env(name, value);
    }
    let tokens = env
        .iter()
        .find(|(n, _)| n == "WELDVISION_TOKENS")
        .map(|(_, v)| v.clone())
        .expect("WELDVISION_TOKENS in the env");
    let admin_token = tokens
        .split([',', '\n', ' '])
        .filter_map(|e| e.trim().strip_prefix("admin:"))
        .map(|t| t.split(':').next().unwrap().to_string())
        .next()
        .expect("an admin token in the example Secret");
    let log = dir.path().join("server.log");
    let child = cmd
        .current_dir(dir.path())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .expect("start weldvision");
    let mut server = Server {
        child: Killed(child),
        url: format!("http://127.0.0.1:{port}"),
        port,
        log,
        store,
        data,
        admin_token,
        _dir: dir,
    };
    let http = http();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        if let Some(status) = server.child.0.try_wait().unwrap() {
            panic!(
                "weldvision exited ({status}) with the Deployment's arguments:\n{}",
                server.log()
            );
        }
        if let Ok(r) = http.get(server.at("/readyz")).send() {
            if r.status().is_success() {
                return server;
            }
        }
        assert!(
            Instant::now() < deadline,
            "weldvision not ready in 60 s:\n{}",
            server.log()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn the_binary_serves_with_the_deployments_arguments() {
    let server = start_as_deployed(&MANIFESTS);
    let http = http();
    let c = MANIFESTS.container();
    for (probe, path) in [("readinessProbe", "/readyz"), ("livenessProbe", "/healthz")] {
        assert_eq!(c[probe]["httpGet"]["path"].as_str(), Some(path));
        let res = http.get(server.at(path)).send().unwrap();
        assert_eq!(res.status(), 200, "{probe} GET {path}:\n{}", server.log());
    }
    // The Secret's store URL reached the binary (here the SQLite file put in its place), not
    // the default SQLite in the data dir.
    assert!(server.store.exists(), "DATABASE_URL's store was not opened");
    assert!(
        !server.data.join("weldvision.db").exists(),
        "the binary used the data dir's SQLite instead of DATABASE_URL"
    );
    // The tokens from the Secret reached the binary: /v1 needs one, the example's admin works.
    let res = http.get(server.at("/v1/models")).send().unwrap();
    assert_eq!(res.status(), 401, "without a token");
    let res = http
        .get(server.at("/v1/models"))
        .bearer_auth(&server.admin_token)
        .send()
        .unwrap();
    assert_eq!(res.status(), 200, "with the example Secret's admin token");
    // The log format the manifest asks for.
    if let Some(format) = serve_options(&argv(&MANIFESTS), &HELP)
        .unwrap()
        .iter()
        .find(|(f, _)| f == "--log-format")
        .and_then(|(_, v)| v.clone())
    {
        let log = server.log();
        let first = log.lines().next().unwrap_or_default();
        if format == "json" {
            assert!(
                serde_json::from_str::<serde_json::Value>(first).is_ok(),
                "--log-format=json logs JSON lines: {first:?}"
            );
        }
    }
    // The metrics the preStop hook reads are the binary's.
    let metrics = http
        .get(server.at("/metrics"))
        .send()
        .unwrap()
        .text()
        .unwrap();
    for name in prestop_metrics(&MANIFESTS) {
        assert!(
            metrics.lines().any(|l| l
                .strip_prefix(name.as_str())
                .is_some_and(|r| r.starts_with([' ', '{']))),
            "/metrics has no {name} (read by the preStop hook)"
        );
    }
}

/// The preStop hook, run against the binary started as deployed: it does not return while a
/// stream session is open, and returns soon after it ends.
#[test]
fn the_prestop_hook_waits_for_an_open_stream() {
    let server = start_as_deployed(&MANIFESTS);
    let http = http();
    let model = serde_json::json!({"image_size": {"width": 640, "height": 480},
        "K": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]],
        "dist": [0.0, 0.0, 0.0, 0.0, 0.0]});
    let res = http
        .post(server.at("/v1/models"))
        .bearer_auth(&server.admin_token)
        .json(&model)
        .send()
        .unwrap();
    assert_eq!(res.status(), 201, "{}", res.text().unwrap());
    let id = res.json::<serde_json::Value>().unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();

    let rt = tokio::runtime::Runtime::new().unwrap();
    let url = format!(
        "ws://127.0.0.1:{}/v1/stream?token={}",
        server.port, server.admin_token
    );
    let mut ws = rt.block_on(async {
        let (mut ws, _) = tokio_tungstenite::connect_async(url)
            .await
            .expect("websocket");
        let start = serde_json::json!({"type": "start", "model_id": id, "measure": ["width"]});
        ws.send(Message::Text(start.to_string().into()))
            .await
            .unwrap();
        let started = next_json(&mut ws).await;
        assert_eq!(started["type"], "started", "{started}");
        ws
    });

    let local = format!("127.0.0.1:{}/", DOCKERFILE.expose);
    let command: Vec<String> =
        strings(&MANIFESTS.container()["lifecycle"]["preStop"]["exec"]["command"])
            .into_iter()
            .map(|w| w.replace(&local, &format!("127.0.0.1:{}/", server.port)))
            .collect();
    assert!(
        command
            .iter()
            .any(|w| w.contains(&format!(":{}/", server.port))),
        "{command:?}"
    );
    let began = Instant::now();
    let mut hook = Killed(
        Command::new(&command[0])
            .args(&command[1..])
            .stdin(Stdio::null())
            .spawn()
            .expect("run the preStop hook"),
    );
    // Well past its first wait and a few polls: a stream is open, so it must still be waiting.
    let script = command.join(" ");
    let first_sleep: u64 = script
        .split("sleep ")
        .nth(1)
        .and_then(|s| s.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok())
        .unwrap_or(0);
    std::thread::sleep(Duration::from_secs(first_sleep + 5));
    assert!(
        hook.0.try_wait().unwrap().is_none(),
        "the preStop hook returned while a stream was open"
    );
    rt.block_on(async {
        ws.send(Message::Text(r#"{"type":"stop"}"#.into()))
            .await
            .unwrap();
        let summary = next_json(&mut ws).await;
        assert_eq!(summary["type"], "summary", "{summary}");
    });
    drop(ws);
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(s) = hook.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "the preStop hook still waits 20 s after the stream ended"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    assert!(status.success(), "the preStop hook failed: {status}");
    assert!(began.elapsed() >= Duration::from_secs(first_sleep + 5));
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn next_json(ws: &mut Ws) -> serde_json::Value {
    loop {
        let msg = tokio::time::timeout(Duration::from_secs(30), ws.next())
            .await
            .expect("an answer in 30 s")
            .expect("the socket open")
            .expect("a message");
        match msg {
            Message::Text(t) => return serde_json::from_str(&t).unwrap(),
            Message::Close(c) => panic!("closed: {c:?}"),
            _ => continue,
        }
    }
}
