//! The container files cannot be built here (no Docker engine), so their package lists are
//! checked against what the build really uses: scripts/install-deps and the binary's own links.

use std::collections::BTreeSet;
use std::process::Command;

fn root(path: &str) -> String {
    std::fs::read_to_string(format!("{}/../../{path}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// The words after `apt-get install` up to the end of that shell command, per Dockerfile stage.
fn stage_packages(dockerfile: &str) -> Vec<BTreeSet<String>> {
    dockerfile
        .split("\nFROM ")
        .skip(1)
        .map(|stage| {
            let joined = stage.replace("\\\n", " ");
            joined
                .lines()
                .filter_map(|l| l.split("apt-get install").nth(1))
                .flat_map(|rest| {
                    rest.split("&&")
                        .next()
                        .unwrap_or("")
                        .split_whitespace()
                        .map(str::to_string)
                        .collect::<Vec<_>>()
                })
                .filter(|w| !w.starts_with('-'))
                .collect()
        })
        .collect()
}

#[test]
fn the_dockerfile_installs_what_the_install_script_installs() {
    let script = root("scripts/install-deps");
    let list = |name: &str| -> Vec<String> {
        let line = script
            .lines()
            .find(|l| l.starts_with(&format!("{name}=(")))
            .unwrap_or_else(|| panic!("{name}=( in install-deps"));
        line[name.len() + 2..]
            .trim_end_matches(')')
            .split_whitespace()
            .map(str::to_string)
            .collect()
    };
    let wanted: BTreeSet<String> = list("PACKAGES")
        .into_iter()
        .chain(list("NODE_PACKAGES"))
        .collect();
    let stages = stage_packages(&root("docker/Dockerfile"));
    assert_eq!(stages.len(), 2, "a build stage and a runtime stage");
    assert_eq!(
        stages[0], wanted,
        "docker build stage vs scripts/install-deps"
    );
}

#[test]
fn the_runtime_image_has_every_opencv_library_the_binary_links() {
    let stages = stage_packages(&root("docker/Dockerfile"));
    let ldd = Command::new("ldd")
        .arg(env!("CARGO_BIN_EXE_weldvision"))
        .output()
        .unwrap();
    let libs: Vec<String> = String::from_utf8_lossy(&ldd.stdout)
        .lines()
        .filter_map(|l| l.split("=>").nth(1))
        .filter_map(|p| p.split_whitespace().next())
        .filter(|p| p.contains("libopencv_"))
        .map(str::to_string)
        .collect();
    assert!(libs.len() >= 4, "the binary links OpenCV: {libs:?}");
    for lib in libs {
        let real = std::fs::canonicalize(&lib).unwrap();
        let owner = Command::new("dpkg").arg("-S").arg(&real).output().unwrap();
        let owner = String::from_utf8_lossy(&owner.stdout);
        let package = owner.split(':').next().unwrap().trim().to_string();
        assert!(
            stages[1].contains(&package),
            "{lib} comes from {package}, missing in the runtime stage"
        );
    }
}

#[test]
fn the_compose_file_sets_only_settings_the_service_knows() {
    let compose = root("docker/compose.yaml");
    let help = Command::new(env!("CARGO_BIN_EXE_weldvision"))
        .args(["serve", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8(help.stdout).unwrap();
    let mut names: Vec<&str> = compose
        .lines()
        .filter_map(|l| l.trim().split_once(':').map(|(k, _)| k))
        .filter(|k| k.starts_with("WELDVISION_") || *k == "DATABASE_URL")
        .collect();
    names.sort_unstable();
    names.dedup();
    assert!(names.len() >= 6, "{names:?}");
    for name in names {
        assert!(
            help.contains(&format!("env: {name}")),
            "compose sets {name}, which `weldvision serve` does not read"
        );
    }
    assert!(compose.contains("rerun --serve-web") && compose.contains("rerun+http://rerun:9876"));
}
