//! The checks of the manifests: each returns the problems it finds (so mutations.rs can break a
//! copy one way at a time and see the right check report it), and the list of them by name.

use super::*;

// The checks: each returns the problems it finds

/// Every document's apiVersion and kind are the ones its file is for, each kind once.
pub(crate) fn check_kinds(m: &Manifests) -> Vec<String> {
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
pub(crate) fn check_kustomization(m: &Manifests) -> Vec<String> {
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
pub(crate) fn check_image(m: &Manifests) -> Vec<String> {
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
pub(crate) fn check_selectors(m: &Manifests) -> Vec<String> {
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
pub(crate) fn check_autoscaling(m: &Manifests) -> Vec<String> {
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
pub(crate) fn check_probes_and_ports(m: &Manifests) -> Vec<String> {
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
pub(crate) fn check_resources(m: &Manifests) -> Vec<String> {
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
pub(crate) fn check_flags(m: &Manifests, help: &Help) -> Vec<String> {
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
pub(crate) fn check_env_names(m: &Manifests, help: &Help) -> Vec<String> {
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
pub(crate) fn check_secret(m: &Manifests) -> Vec<String> {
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

/// The preStop hook only lets the endpoints drop the pod, a sleep of 3-30 s: the binary drains
/// itself from SIGTERM, so a hook that waits for open streams holds SIGTERM back while /readyz
/// still answers 200 and new streams keep coming. The grace period covers the sleep and the drain.
pub(crate) fn check_prestop(m: &Manifests, help: &Help) -> Vec<String> {
    let mut problems = vec![];
    let command = strings(&m.container()["lifecycle"]["preStop"]["exec"]["command"]);
    if command.is_empty() {
        return vec![
            "no lifecycle.preStop.exec.command: SIGTERM may come before the endpoints drop the pod, and new streams are refused meanwhile"
                .into(),
        ];
    }
    let script = command.join(" ");
    if ["weldvision_", "while", "until", "curl"]
        .iter()
        .any(|w| script.contains(w))
    {
        problems.push(format!(
            "the preStop hook waits on the service ({script:?}): the binary drains itself from SIGTERM, a hook that waits holds SIGTERM back while /readyz still says 200; sleep only"
        ));
    }
    let Some(sleep) = prestop_sleep(m) else {
        problems.push(format!(
            "the preStop hook is not a sleep of N seconds: {script:?}"
        ));
        return problems;
    };
    if !(3..=30).contains(&sleep) {
        problems.push(format!(
            "the preStop hook sleeps {sleep} s: enough for the endpoints to drop the pod is 3-30 s"
        ));
    }
    let drain = serve_options(&argv(m), help)
        .ok()
        .and_then(|o| option(&o, "--drain-seconds").and_then(|v| v.parse::<u64>().ok()))
        .unwrap_or(60);
    let grace = m.deployment()["spec"]["template"]["spec"]["terminationGracePeriodSeconds"]
        .as_u64()
        .unwrap_or(30);
    if grace < sleep + drain + 10 {
        problems.push(format!(
            "terminationGracePeriodSeconds {grace} does not cover the preStop sleep ({sleep} s), --drain-seconds ({drain}) and 10 s to exit"
        ));
    }
    problems
}

/// The seconds the preStop hook sleeps: `sleep N`, alone or as the whole `sh -c` script.
pub(crate) fn prestop_sleep(m: &Manifests) -> Option<u64> {
    let command = strings(&m.container()["lifecycle"]["preStop"]["exec"]["command"]);
    let words: Vec<&str> = match command.iter().map(String::as_str).collect::<Vec<_>>()[..] {
        ["sh", "-c", script] => script.split_whitespace().collect(),
        ref c => c.to_vec(),
    };
    match words[..] {
        ["sleep", n] => n.parse().ok(),
        _ => None,
    }
}

pub(crate) type Check = fn(&Manifests) -> Vec<String>;

/// Every check by name.
pub(crate) const CHECKS: &[(&str, Check)] = &[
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
    ("prestop", |m| check_prestop(m, &HELP)),
];

pub(crate) fn assert_clean(name: &str, problems: Vec<String>) {
    assert!(problems.is_empty(), "{name}:\n  {}", problems.join("\n  "));
}
