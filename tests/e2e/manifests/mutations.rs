//! Every check can fail: a copy of the manifests broken one way per case must be reported by the
//! check named for it, while the untouched manifests pass every check.

use super::*;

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
        ("prestop", "preStop waits for the open streams", |m| {
            set(
                &mut m.container_mut()["lifecycle"]["preStop"]["exec"]["command"],
                "[sh, -c, \"sleep 10; while curl -fsS http://127.0.0.1:8080/metrics | grep -q '^weldvision_stream_sessions [1-9]'; do sleep 2; done\"]",
            )
        }),
        ("prestop", "preStop sleeps ten minutes", |m| {
            set(
                &mut m.container_mut()["lifecycle"]["preStop"]["exec"]["command"],
                "[sleep, \"600\"]",
            )
        }),
        ("prestop", "the grace period shorter than the drain", |m| {
            set(
                &mut m.one_mut("Deployment")["spec"]["template"]["spec"]
                    ["terminationGracePeriodSeconds"],
                "600",
            )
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
