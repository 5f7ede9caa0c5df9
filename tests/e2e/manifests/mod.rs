//! The Kubernetes manifests in docker/k8s, checked offline against the real `weldvision` binary:
//! every YAML document parses with the kind and apiVersion its file is for, labels and selectors
//! agree across Deployment, Service, PodDisruptionBudget and HorizontalPodAutoscaler, probes and
//! ports line up, every flag and env var the Deployment gives is one `weldvision serve --help`
//! lists, the binary started with the Deployment's arguments answers /readyz and /healthz, and
//! drains on SIGTERM after its preStop sleep with a stream open. Owns these checks only: the manifests are docker/k8s's,
//! what the service does is tests/e2e's.
//!
//! Each check is a function returning the problems it finds, so that one test can break a copy
//! of the manifests one way at a time and see the right check report it.

use std::collections::{BTreeMap, BTreeSet};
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
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(path)
}

fn read(path: &str) -> String {
    std::fs::read_to_string(repo(path)).unwrap_or_else(|e| panic!("reading {path}: {e}"))
}
mod checks;
mod loading;
mod mutations;
mod running;

use checks::*;
use loading::*;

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
    assert_clean("prestop", check_prestop(&MANIFESTS, &HELP));
}
