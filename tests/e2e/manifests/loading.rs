//! Loading the manifests of docker/k8s (every YAML document, the raw texts), what the image and
//! the binary say (the Dockerfile's EXPOSE and ENTRYPOINT, `serve --help`), and the container's
//! command line. Owns reading; the checks are checks.rs's.

use super::*;

// Loading

#[derive(Clone)]
pub(crate) struct Doc {
    pub(crate) file: String,
    pub(crate) value: Value,
}

/// Every document of every YAML file in docker/k8s, with the raw texts.
#[derive(Clone)]
pub(crate) struct Manifests {
    pub(crate) docs: Vec<Doc>,
    pub(crate) texts: BTreeMap<String, String>,
}

pub(crate) static MANIFESTS: LazyLock<Manifests> = LazyLock::new(load);

pub(crate) fn load() -> Manifests {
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
    pub(crate) fn of_kind(&self, kind: &str) -> Vec<&Value> {
        self.docs
            .iter()
            .filter(|d| d.value["kind"].as_str() == Some(kind))
            .map(|d| &d.value)
            .collect()
    }

    /// The one document of `kind` (kinds() reports when there is not exactly one).
    pub(crate) fn one(&self, kind: &str) -> &Value {
        let all = self.of_kind(kind);
        assert_eq!(all.len(), 1, "exactly one {kind} in docker/k8s");
        all[0]
    }

    pub(crate) fn one_mut(&mut self, kind: &str) -> &mut Value {
        self.docs
            .iter_mut()
            .find(|d| d.value["kind"].as_str() == Some(kind))
            .map(|d| &mut d.value)
            .unwrap_or_else(|| panic!("no {kind}"))
    }

    pub(crate) fn deployment(&self) -> &Value {
        self.one("Deployment")
    }

    /// The pod's one container.
    pub(crate) fn container(&self) -> &Value {
        &self.deployment()["spec"]["template"]["spec"]["containers"][0]
    }

    pub(crate) fn container_mut(&mut self) -> &mut Value {
        &mut self.one_mut("Deployment")["spec"]["template"]["spec"]["containers"][0]
    }

    /// (name, number) of each declared container port.
    pub(crate) fn container_ports(&self) -> Vec<(Option<String>, u64)> {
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
    pub(crate) fn resolve_port(&self, port: &Value) -> Option<u64> {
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
    pub(crate) fn secret_value(&self, secret: &str, key: &str) -> Option<String> {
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

pub(crate) fn seq(v: &Value) -> &[Value] {
    v.as_sequence().map(Vec::as_slice).unwrap_or(&[])
}

pub(crate) fn strings(v: &Value) -> Vec<String> {
    seq(v)
        .iter()
        .map(|s| match s {
            Value::String(s) => s.clone(),
            other => serde_yaml::to_string(other).unwrap().trim().to_string(),
        })
        .collect()
}

/// A label map as sorted pairs (empty when it is not a map of strings).
pub(crate) fn labels(v: &Value) -> BTreeMap<String, String> {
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
pub(crate) struct Dockerfile {
    pub(crate) expose: u64,
    pub(crate) entrypoint: Vec<String>,
}

pub(crate) static DOCKERFILE: LazyLock<Dockerfile> = LazyLock::new(|| {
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
pub(crate) struct Help {
    /// Long flag → whether it takes a value (`--addr <ADDR>`) or is a switch.
    pub(crate) flags: BTreeMap<String, bool>,
    /// `[env: NAME=…]` (or `[env: NAME]` for hidden values) of every option.
    pub(crate) envs: BTreeSet<String>,
}

pub(crate) static HELP: LazyLock<Help> = LazyLock::new(|| {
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

pub(crate) fn parse_help(text: &str) -> Help {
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
pub(crate) fn argv(m: &Manifests) -> Vec<String> {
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
pub(crate) fn serve_options(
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

pub(crate) fn option<'a>(options: &'a [(String, Option<String>)], flag: &str) -> Option<&'a str> {
    options
        .iter()
        .find(|(f, _)| f == flag)
        .and_then(|(_, v)| v.as_deref())
}
