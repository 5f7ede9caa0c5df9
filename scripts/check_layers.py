#!/usr/bin/env python3
"""
Check that the weldvision workspace crates respect their layers.

Reads `cargo metadata --format-version 1 --offline` (or, if that fails, the
same without `--offline`), or a metadata JSON file given with `--metadata`,
and fails with one line per violation when:

1. a workspace crate has a normal or build dependency on a workspace crate
   that is not in its allowed list below (a higher layer: the wrong way; the
   same layer; or a lower one it has no business with);
2. a dev-dependency goes to a higher or same-layer crate other than
   `weldvision-synth` / `weldvision-testkit`, or would close a cycle (the
   dev-dependency itself depends, through normal/build deps, on the crate);
   `weldvision-testkit` as a normal or build dependency is always a violation;
3. a crate pulls a forbidden external crate (OpenCV, Rerun, axum, sqlx, ...),
   directly (normal or build dependency) or transitively through the resolved
   graph (`resolve.nodes`, normal edges only);
4. a workspace member is not in the layer table.

Usage:
    scripts/check_layers.py                     # runs cargo metadata
    scripts/check_layers.py --metadata FILE     # reads saved metadata JSON
    scripts/check_layers.py --self-test         # synthetic cases, no cargo

Python 3 standard library only. Never builds anything.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections import deque

# --------------------------------------------------------------------------------------------------
# The rule. This table is the one place it is written.
#
# crate -> (layer, workspace crates it may have as normal/build dependencies)
# Dev-dependencies are not listed: any lower layer, plus synth and testkit from
# anywhere, as long as no cycle is closed.

LAYERS: dict[str, dict] = {
    # Wire types of the HTTP/WebSocket API (serde + utoipa); plain data, no maths, no OpenCV.
    "weldvision-api": {"layer": 0, "deps": []},
    # nalgebra maths: poses, planes, projections, uncertainty. Pulls nothing but nalgebra.
    "weldvision-geometry": {"layer": 0, "deps": []},
    # OpenCV image work: detection, calibration, stripe extraction.
    "weldvision-vision": {"layer": 1, "deps": ["weldvision-geometry", "weldvision-api"]},
    # Rendered synthetic scenes with their ground truth (for tests, benches, `synth` CLI).
    "weldvision-synth": {"layer": 1, "deps": ["weldvision-geometry", "weldvision-api"]},
    # The product's operations: measure, position, width/depth tracking.
    "weldvision-measure": {
        "layer": 2,
        "deps": ["weldvision-vision", "weldvision-geometry", "weldvision-api"],
    },
    # Persistence: SQLite/PostgreSQL via sqlx, image storage.
    "weldvision-store": {"layer": 2, "deps": ["weldvision-api"]},
    # Test-only helpers; only ever a dev-dependency of other crates.
    "weldvision-testkit": {"layer": 3, "deps": ["weldvision-api", "weldvision-geometry"]},
    # The binary: HTTP, streams, Rerun, MQTT, CLI. May use anything (but testkit only as dev).
    "weldvision": {
        "layer": 4,
        "deps": [
            "weldvision-api",
            "weldvision-geometry",
            "weldvision-vision",
            "weldvision-synth",
            "weldvision-measure",
            "weldvision-store",
        ],
    },
}

# Crates any other crate may take as a dev-dependency (subject to the cycle check).
DEV_FROM_ANYWHERE = ("weldvision-synth", "weldvision-testkit")

# Crates that may only ever be dev-dependencies.
DEV_ONLY = ("weldvision-testkit",)

# Forbidden external crates. Each entry: which workspace crates may pull it
# ("only_in") or which may not ("not_in"), and a display name for messages.
EXTERNAL: dict[str, dict] = {
    "opencv": {
        "show": "OpenCV",
        "only_in": ["weldvision-vision", "weldvision-synth", "weldvision-measure", "weldvision"],
    },
    "rerun": {"show": "Rerun", "only_in": ["weldvision"]},
    "axum": {"show": "axum", "only_in": ["weldvision"]},
    "utoipa-axum": {"show": "utoipa-axum", "only_in": ["weldvision"]},
    "tokio-tungstenite": {"show": "tokio-tungstenite", "only_in": ["weldvision"]},
    "rumqttc": {"show": "rumqttc (MQTT)", "only_in": ["weldvision"]},
    "sqlx": {"show": "sqlx", "only_in": ["weldvision-store", "weldvision"]},
    "nalgebra": {"show": "nalgebra", "not_in": ["weldvision-api"]},
    # geometry is pure maths: nalgebra and std only.
    "tokio": {"show": "tokio", "not_in": ["weldvision-geometry"]},
}

PREFIX = "weldvision-"


def short(crate: str) -> str:
    return crate[len(PREFIX) :] if crate.startswith(PREFIX) else crate


def external_forbidden(crate: str, ext: str) -> bool:
    rule = EXTERNAL[ext]
    if "only_in" in rule:
        return crate not in rule["only_in"]
    return crate in rule["not_in"]


def external_message(crate: str, ext: str) -> str:
    rule = EXTERNAL[ext]
    if crate == "weldvision-geometry":
        return f"geometry must not pull {rule['show']}"
    if "only_in" in rule:
        where = ", ".join(short(c) for c in rule["only_in"])
        return f"{short(crate)} must not pull {rule['show']} ({ext} only in {where})"
    return f"{short(crate)} must not pull {rule['show']}"


# --------------------------------------------------------------------------------------------------
# Checking


def dep_kind_name(kind) -> str:
    return "normal" if kind is None else kind


def check(metadata: dict) -> tuple[list[str], str]:
    """Returns (violations, summary line). Pure function of the metadata document."""
    violations: list[str] = []

    packages_by_id = {p["id"]: p for p in metadata["packages"]}
    members = [packages_by_id[i] for i in metadata["workspace_members"]]
    member_names = {p["name"] for p in members}

    # 4. Members not in the table.
    for name in sorted(member_names - LAYERS.keys()):
        violations.append(
            f"{name}: workspace member not in the layer table "
            "(add it to the layer table in scripts/check_layers.py)"
        )
    known = {n for n in member_names if n in LAYERS}

    # Workspace edges, deduplicated: (from, to) -> set of kinds ("normal", "build", "dev").
    ws_edges: dict[tuple[str, str], set[str]] = {}
    # Direct external deps (normal/build): (crate, ext) -> set of kinds.
    ext_direct: dict[tuple[str, str], set[str]] = {}
    for pkg in members:
        for dep in pkg["dependencies"]:
            kind = dep_kind_name(dep.get("kind"))
            name = dep["name"]  # the package name, even when renamed
            if name in member_names:
                ws_edges.setdefault((pkg["name"], name), set()).add(kind)
            elif name in EXTERNAL and kind != "dev":
                ext_direct.setdefault((pkg["name"], name), set()).add(kind)

    # Non-dev workspace graph, for the cycle check.
    non_dev: dict[str, set[str]] = {n: set() for n in member_names}
    for (a, b), kinds in ws_edges.items():
        if kinds - {"dev"}:
            non_dev[a].add(b)

    def non_dev_path(start: str, goal: str) -> list[str] | None:
        prev = {start: None}
        queue = deque([start])
        while queue:
            cur = queue.popleft()
            if cur == goal:
                path = []
                while cur is not None:
                    path.append(cur)
                    cur = prev[cur]
                return path[::-1]
            for nxt in sorted(non_dev.get(cur, ())):
                if nxt not in prev:
                    prev[nxt] = cur
                    queue.append(nxt)
        return None

    n_ws_edges = 0
    n_dev_edges = 0
    for (a, b), kinds in sorted(ws_edges.items()):
        if a not in known or b not in known:
            continue  # reported as unknown members
        la, lb = LAYERS[a]["layer"], LAYERS[b]["layer"]

        # 1. Normal and build dependencies.
        for kind in sorted(kinds - {"dev"}):
            n_ws_edges += 1
            tag = "" if kind == "normal" else f" ({kind})"
            if b in DEV_ONLY:
                violations.append(
                    f"{a} -> {b}{tag}: {short(b)} may only be a dev-dependency"
                )
            elif b in LAYERS[a]["deps"]:
                pass
            elif a == b:
                violations.append(f"{a} -> {b}{tag}: a crate must not depend on itself")
            elif lb > la:
                violations.append(
                    f"{a} -> {b}{tag}: wrong way, {short(a)} (layer {la}) must not depend "
                    f"on {short(b)} (layer {lb})"
                )
            elif lb == la:
                violations.append(
                    f"{a} -> {b}{tag}: same layer ({la}), {short(a)} must not depend on {short(b)}"
                )
            else:
                allowed = ", ".join(short(c) for c in LAYERS[a]["deps"]) or "no workspace crate"
                violations.append(
                    f"{a} -> {b}{tag}: not an allowed dependency of {short(a)} "
                    f"(allowed: {allowed})"
                )

        # 2. Dev-dependencies.
        if "dev" in kinds:
            n_dev_edges += 1
            if not (lb < la or b in DEV_FROM_ANYWHERE):
                violations.append(
                    f"{a} -> {b} (dev): dev-dependencies only on lower layers or on "
                    f"{' / '.join(short(c) for c in DEV_FROM_ANYWHERE)} "
                    f"({short(a)} is layer {la}, {short(b)} is layer {lb})"
                )
            else:
                cycle = non_dev_path(b, a)
                if cycle is not None:
                    violations.append(
                        f"{a} -> {b} (dev): dev-dependency would close a cycle "
                        f"({' -> '.join(cycle)})"
                    )

    # 3a. Forbidden external crates, direct (normal and build).
    reported: set[tuple[str, str]] = set()
    for (crate, ext), kinds in sorted(ext_direct.items()):
        if crate in known and external_forbidden(crate, ext):
            tag = "" if kinds == {"normal"} else f" ({', '.join(sorted(kinds))})"
            violations.append(f"{crate} -> {ext}{tag}: {external_message(crate, ext)}")
            reported.add((crate, ext))

    # 3b. Forbidden external crates, transitively through the resolved graph
    # (normal edges only). The search does not enter another workspace crate that
    # is itself forbidden the same external crate: that one is reported on its own.
    resolve = metadata.get("resolve")
    transitive_note = ""
    if resolve and resolve.get("nodes") is not None:
        graph: dict[str, list[str]] = {}
        for node in resolve["nodes"]:
            graph[node["id"]] = [
                d["pkg"]
                for d in node.get("deps", [])
                if any(k.get("kind") is None for k in d.get("dep_kinds", []))
            ]

        def pkg_name(pkg_id: str) -> str:
            pkg = packages_by_id.get(pkg_id)
            return pkg["name"] if pkg else pkg_id

        member_ids = {p["id"]: p["name"] for p in members}
        for pkg in sorted(members, key=lambda p: p["name"]):
            crate = pkg["name"]
            if crate not in known:
                continue
            for ext in sorted(EXTERNAL):
                if not external_forbidden(crate, ext) or (crate, ext) in reported:
                    continue
                prev = {pkg["id"]: None}
                queue = deque([pkg["id"]])
                found = None
                while queue and found is None:
                    cur = queue.popleft()
                    for nxt in graph.get(cur, []):
                        if nxt in prev:
                            continue
                        other = member_ids.get(nxt)
                        if other is not None and other in LAYERS and external_forbidden(other, ext):
                            continue
                        prev[nxt] = cur
                        if pkg_name(nxt) == ext:
                            found = nxt
                            break
                        queue.append(nxt)
                if found is not None:
                    path = []
                    cur = found
                    while cur is not None:
                        path.append(pkg_name(cur))
                        cur = prev[cur]
                    violations.append(
                        f"{' -> '.join(reversed(path))}: {external_message(crate, ext)}"
                    )
                    reported.add((crate, ext))
    else:
        transitive_note = " (no resolve graph: transitive external check skipped)"

    summary = (
        f"layers ok: {len(member_names)} crates, {n_ws_edges} workspace edges, "
        f"{n_dev_edges} dev edges checked{transitive_note}"
    )
    return violations, summary


# --------------------------------------------------------------------------------------------------
# Reading metadata


def repo_root() -> str:
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def cargo_metadata(manifest_path: str | None) -> dict:
    base = ["cargo", "metadata", "--format-version", "1"]
    if manifest_path:
        base += ["--manifest-path", manifest_path]
    errors = []
    for cmd in (base + ["--offline"], base):
        try:
            out = subprocess.run(
                cmd, cwd=repo_root(), capture_output=True, text=True, check=False
            )
        except FileNotFoundError:
            sys.exit("check_layers: cargo not found")
        if out.returncode == 0:
            return json.loads(out.stdout)
        errors.append(f"$ {' '.join(cmd)}\n{out.stderr.strip()}")
    sys.exit("check_layers: cargo metadata failed:\n" + "\n\n".join(errors))


# --------------------------------------------------------------------------------------------------
# Self-test: synthetic metadata shaped like real `cargo metadata --format-version 1` output.

REGISTRY = "registry+https://github.com/rust-lang/crates.io-index"
WS_ROOT = "/ws"

# Workspace crates of the good layout: name -> (directory, normal deps, build deps, dev deps).
GOOD_WORKSPACE = {
    "weldvision-api": ("api", ["serde", "serde_json", "thiserror", "utoipa"], [], []),
    "weldvision-geometry": ("geometry", ["nalgebra"], [], ["proptest"]),
    "weldvision-vision": (
        "vision",
        ["opencv", "weldvision-geometry", "weldvision-api", "thiserror"],
        [],
        ["weldvision-synth", "weldvision-testkit", "proptest"],
    ),
    "weldvision-synth": (
        "synth",
        ["opencv", "weldvision-geometry", "weldvision-api", "rayon"],
        [],
        ["weldvision-testkit"],
    ),
    "weldvision-measure": (
        "measure",
        ["opencv", "weldvision-vision", "weldvision-geometry", "weldvision-api", "rayon"],
        [],
        ["weldvision-synth", "weldvision-testkit", "weldvision-geometry", "criterion"],
    ),
    "weldvision-store": (
        "store",
        ["sqlx", "weldvision-api", "serde_json", "tokio"],
        [],
        ["weldvision-testkit", "weldvision-geometry", "tempfile"],
    ),
    "weldvision-testkit": ("testkit", ["weldvision-api", "weldvision-geometry", "serde_yaml"], [], []),
    "weldvision": (
        # the directory matches the name, so cargo leaves the name out of the id
        "weldvision",
        [
            "weldvision-api", "weldvision-geometry", "weldvision-vision", "weldvision-synth",
            "weldvision-measure", "weldvision-store", "axum", "utoipa-axum", "tokio",
            "tokio-tungstenite", "rerun", "rumqttc", "opencv", "sqlx", "nalgebra", "clap",
        ],
        ["cc"],
        ["weldvision-testkit", "weldvision-synth", "reqwest"],
    ),
}

# External packages: name -> (version, normal deps, build deps).
GOOD_EXTERNAL = {
    "serde": ("1.0.230", [], []),
    "serde_json": ("1.0.157", ["serde"], []),
    "thiserror": ("2.0.21", [], []),
    "utoipa": ("5.5.0", ["serde", "serde_json"], []),
    "num-traits": ("0.2.19", [], []),
    "nalgebra": ("0.33.3", ["num-traits"], []),
    "cc": ("1.14.0", [], []),
    "clang": ("2.0.0", [], []),
    "opencv": ("0.101.1", ["num-traits"], ["cc", "clang"]),
    "rayon": ("1.12.0", [], []),
    "proptest": ("1.12.0", [], []),
    "criterion": ("0.5.1", ["rayon", "serde"], []),
    "tempfile": ("3.27.0", [], []),
    "serde_yaml": ("0.9.34+deprecated", ["serde"], []),
    "tokio": ("1.54.1", [], []),
    "sqlx-core": ("0.8.6", ["tokio", "serde"], []),
    "sqlx": ("0.8.6", ["sqlx-core"], []),
    "axum": ("0.8.9", ["tokio", "serde"], []),
    "utoipa-axum": ("0.2.0", ["axum", "utoipa"], []),
    "tokio-tungstenite": ("0.29.0", ["tokio"], []),
    "re_sdk": ("0.36.3", ["tokio", "serde"], []),
    "rerun": ("0.36.3", ["re_sdk"], []),
    "rumqttc": ("0.25.1", ["tokio"], []),
    "clap": ("4.6.10", [], []),
    "reqwest": ("0.12.28", ["tokio", "serde"], []),
}


def make_metadata(workspace: dict, external: dict, extra_dep_fields: dict | None = None) -> dict:
    """Builds a `cargo metadata --format-version 1` document (the fields this
    script reads, with the shape and neighbours real output has).

    extra_dep_fields: {(crate, dep name): {field: value}} to override fields
    of a dependency entry (e.g. "rename", "optional", "target")."""
    extra_dep_fields = extra_dep_fields or {}

    def ws_dir(name):
        return f"{WS_ROOT}/{workspace[name][0]}"

    def ws_id(name):
        d = workspace[name][0]
        # cargo writes `path+file:///dir#name@ver`, or `path+file:///dir#ver` when
        # the directory's last component is the package name.
        return f"path+file://{ws_dir(name)}#" + ("" if d == name else f"{name}@") + "0.1.0"

    def ext_id(name):
        return f"{REGISTRY}#{name}@{external[name][0]}"

    def pkg_id(name):
        return ws_id(name) if name in workspace else ext_id(name)

    def lib_name(name, rename=None):
        return (rename or name).replace("-", "_")

    def dep_entry(owner, name, kind):
        entry = {
            "name": name,
            "source": None if name in workspace else REGISTRY,
            "req": "*" if name in workspace else "^" + external[name][0].split(".")[0],
            "kind": kind,
            "rename": None,
            "optional": False,
            "uses_default_features": True,
            "features": [],
            "target": None,
            "registry": None,
        }
        if name in workspace:
            entry["path"] = ws_dir(name)
        entry.update(extra_dep_fields.get((owner, name), {}))
        return entry

    def package(name, version, source, manifest_dir, deps, lib):
        return {
            "name": name,
            "version": version,
            "id": pkg_id(name),
            "license": "MIT",
            "license_file": None,
            "description": None,
            "source": source,
            "dependencies": deps,
            "targets": [
                {
                    "kind": ["lib"] if lib else ["bin"],
                    "crate_types": ["lib"] if lib else ["bin"],
                    "name": lib_name(name),
                    "src_path": f"{manifest_dir}/src/{'lib' if lib else 'main'}.rs",
                    "edition": "2021",
                    "doc": True,
                    "doctest": lib,
                    "test": True,
                }
            ],
            "features": {},
            "manifest_path": f"{manifest_dir}/Cargo.toml",
            "metadata": None,
            "publish": None,
            "authors": [],
            "categories": [],
            "keywords": [],
            "readme": None,
            "repository": None,
            "homepage": None,
            "documentation": None,
            "edition": "2021",
            "links": None,
            "default_run": None,
            "rust_version": "1.88" if source is None else None,
        }

    packages = []
    nodes = []
    for name, (_dir, normal, build, dev) in workspace.items():
        deps = (
            [dep_entry(name, d, None) for d in normal]
            + [dep_entry(name, d, "dev") for d in dev]
            + [dep_entry(name, d, "build") for d in build]
        )
        packages.append(package(name, "0.1.0", None, ws_dir(name), deps, name != "weldvision"))
        nodes.append(resolve_node(pkg_id(name), deps, pkg_id, lib_name, workspace))
    for name, (version, normal, build) in external.items():
        src_dir = f"/home/u/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f/{name}-{version}"
        deps = [dep_entry(name, d, None) for d in normal] + [
            dep_entry(name, d, "build") for d in build
        ]
        packages.append(package(name, version, REGISTRY, src_dir, deps, True))
        nodes.append(resolve_node(pkg_id(name), deps, pkg_id, lib_name, workspace))

    members = [pkg_id(n) for n in workspace]
    return {
        "packages": sorted(packages, key=lambda p: p["id"]),
        "workspace_members": members,
        "workspace_default_members": members,
        "resolve": {"nodes": sorted(nodes, key=lambda n: n["id"]), "root": None},
        "target_directory": f"{WS_ROOT}/target",
        "build_directory": f"{WS_ROOT}/target",
        "version": 1,
        "workspace_root": WS_ROOT,
        "metadata": None,
    }


def resolve_node(node_id, deps, pkg_id, lib_name, workspace):
    """A `resolve.nodes[]` entry: deps grouped by package, each with its dep_kinds.
    Dev-dependencies of non-workspace packages are not resolved, as in cargo."""
    by_pkg: dict[str, dict] = {}
    for dep in deps:
        if dep["kind"] == "dev" and not node_id.startswith("path+"):
            continue
        pid = pkg_id(dep["name"])
        entry = by_pkg.setdefault(
            pid, {"name": lib_name(dep["name"], dep.get("rename")), "pkg": pid, "dep_kinds": []}
        )
        entry["dep_kinds"].append({"kind": dep["kind"], "target": dep.get("target")})
    return {
        "id": node_id,
        "dependencies": sorted(by_pkg),
        "deps": sorted(by_pkg.values(), key=lambda e: e["pkg"]),
        "features": [],
    }


def variant(
    normal_add=(), dev_add=(), build_add=(), normal_remove=(), external_add=None, members_add=None
):
    """A copy of the good layout with some edges planted."""
    ws = {k: (v[0], list(v[1]), list(v[2]), list(v[3])) for k, v in GOOD_WORKSPACE.items()}
    ext = dict(GOOD_EXTERNAL)
    for crate, dep in normal_add:
        ws[crate][1].append(dep)
    for crate, dep in dev_add:
        ws[crate][3].append(dep)
    for crate, dep in build_add:
        ws[crate][2].append(dep)
    for crate, dep in normal_remove:
        ws[crate][1].remove(dep)
    ext.update(external_add or {})
    ws.update(members_add or {})
    return ws, ext


def self_test() -> int:
    cases = []  # (title, metadata, expected violations)

    cases.append(("good layout", make_metadata(GOOD_WORKSPACE, GOOD_EXTERNAL), []))

    ws, ext = variant(normal_add=[("weldvision-geometry", "opencv")])
    cases.append(
        (
            "geometry -> opencv",
            make_metadata(ws, ext),
            ["weldvision-geometry -> opencv: geometry must not pull OpenCV"],
        )
    )

    ws, ext = variant(normal_add=[("weldvision-vision", "weldvision-measure")])
    cases.append(
        (
            "vision -> measure (wrong way)",
            make_metadata(ws, ext),
            [
                "weldvision-vision -> weldvision-measure: wrong way, vision (layer 1) "
                "must not depend on measure (layer 2)"
            ],
        )
    )

    ws, ext = variant(normal_add=[("weldvision-api", "weldvision-geometry")])
    cases.append(
        (
            "api -> geometry (same layer)",
            make_metadata(ws, ext),
            [
                "weldvision-api -> weldvision-geometry: same layer (0), api must not "
                "depend on geometry",
                # api now pulls nalgebra through geometry
                "weldvision-api -> weldvision-geometry -> nalgebra: api must not pull nalgebra",
            ],
        )
    )

    ws, ext = variant(
        normal_add=[("weldvision-measure", "fancy-plots")],
        external_add={"fancy-plots": ("0.3.1", ["rerun", "serde"], [])},
    )
    cases.append(
        (
            "measure pulls rerun through an intermediate crate",
            make_metadata(ws, ext),
            [
                "weldvision-measure -> fancy-plots -> rerun: measure must not pull Rerun "
                "(rerun only in weldvision)"
            ],
        )
    )

    ws, ext = variant(normal_add=[("weldvision-store", "weldvision-testkit")])
    cases.append(
        (
            "testkit as a normal dependency",
            make_metadata(ws, ext),
            ["weldvision-store -> weldvision-testkit: testkit may only be a dev-dependency"],
        )
    )

    ws, ext = variant(dev_add=[("weldvision-geometry", "weldvision-synth")])
    cases.append(
        (
            "dev-dependency cycle",
            make_metadata(ws, ext),
            [
                "weldvision-geometry -> weldvision-synth (dev): dev-dependency would close "
                "a cycle (weldvision-synth -> weldvision-geometry)"
            ],
        )
    )

    ws, ext = variant(
        members_add={"weldvision-foo": ("foo", ["weldvision-api"], [], [])},
        normal_add=[("weldvision", "weldvision-foo")],
    )
    cases.append(
        (
            "unknown member",
            make_metadata(ws, ext),
            [
                "weldvision-foo: workspace member not in the layer table "
                "(add it to the layer table in scripts/check_layers.py)"
            ],
        )
    )

    # A few more, for the corners of the rules and of the metadata shape.

    ws, ext = variant(dev_add=[("weldvision-vision", "weldvision-measure")])
    cases.append(
        (
            "dev-dependency on a higher layer",
            make_metadata(ws, ext),
            [
                "weldvision-vision -> weldvision-measure (dev): dev-dependencies only on "
                "lower layers or on synth / testkit (vision is layer 1, measure is layer 2)"
            ],
        )
    )

    ws, ext = variant(dev_add=[("weldvision-testkit", "weldvision-measure")])
    cases.append(("testkit may dev-depend on a lower layer", make_metadata(ws, ext), []))

    ws, ext = variant(dev_add=[("weldvision-api", "weldvision-testkit")])
    cases.append(
        (
            "dev-dependency on testkit from a crate testkit depends on",
            make_metadata(ws, ext),
            [
                "weldvision-api -> weldvision-testkit (dev): dev-dependency would close "
                "a cycle (weldvision-testkit -> weldvision-api)"
            ],
        )
    )

    ws, ext = variant(normal_add=[("weldvision-store", "opencv")])
    cases.append(
        (
            "renamed dependency (opencv as cv)",
            make_metadata(ws, ext, {("weldvision-store", "opencv"): {"rename": "cv"}}),
            [
                "weldvision-store -> opencv: store must not pull OpenCV "
                "(opencv only in vision, synth, measure, weldvision)"
            ],
        )
    )

    ws, ext = variant(build_add=[("weldvision-geometry", "sqlx")])
    cases.append(
        (
            "build-dependency on sqlx in geometry",
            make_metadata(ws, ext),
            ["weldvision-geometry -> sqlx (build): geometry must not pull sqlx"],
        )
    )

    ws, ext = variant(
        normal_add=[("weldvision-synth", "ws-helpers")],
        external_add={"ws-helpers": ("1.0.0", ["tokio-tungstenite"], [])},
    )
    cases.append(
        (
            "tokio-tungstenite transitively (lib name differs from package name)",
            make_metadata(ws, ext),
            [
                "weldvision-synth -> ws-helpers -> tokio-tungstenite: synth must not pull "
                "tokio-tungstenite (tokio-tungstenite only in weldvision)"
            ],
        )
    )

    ws, ext = variant(normal_add=[("weldvision-vision", "rerun")])
    cases.append(
        (
            "vision -> rerun is reported at vision, not again at measure",
            make_metadata(ws, ext),
            [
                "weldvision-vision -> rerun: vision must not pull Rerun "
                "(rerun only in weldvision)"
            ],
        )
    )

    ws, ext = variant(normal_add=[("weldvision-store", "weldvision-geometry")])
    cases.append(
        (
            "lower layer but not in the allowed list",
            make_metadata(ws, ext),
            [
                "weldvision-store -> weldvision-geometry: not an allowed dependency of "
                "store (allowed: api)"
            ],
        )
    )

    # The document survives a JSON round trip (it is what cargo would print).
    failures = 0
    for title, metadata, expected in cases:
        metadata = json.loads(json.dumps(metadata))
        got, summary = check(metadata)
        ok = sorted(got) == sorted(expected)
        if not ok:
            failures += 1
        print(f"{'ok  ' if ok else 'FAIL'} {title}")
        shown = got if got else [summary]
        for line in shown:
            print(f"       {line}")
        if not ok:
            for line in sorted(set(expected) - set(got)):
                print(f"       missing:    {line}")
            for line in sorted(set(got) - set(expected)):
                print(f"       unexpected: {line}")
    print(f"self-test: {len(cases) - failures}/{len(cases)} cases behaved")
    return 1 if failures else 0


# --------------------------------------------------------------------------------------------------


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].strip())
    parser.add_argument("--metadata", metavar="FILE", help="read cargo metadata JSON from FILE")
    parser.add_argument("--manifest-path", metavar="PATH", help="passed to cargo metadata")
    parser.add_argument("--self-test", action="store_true", help="run the synthetic cases")
    args = parser.parse_args()

    if args.self_test:
        sys.exit(self_test())

    if args.metadata:
        with open(args.metadata, encoding="utf-8") as f:
            metadata = json.load(f)
    else:
        metadata = cargo_metadata(args.manifest_path)

    violations, summary = check(metadata)
    member_names = {
        p["name"] for p in metadata["packages"] if p["id"] in set(metadata["workspace_members"])
    }
    missing = sorted(LAYERS.keys() - member_names)
    if missing:
        print(f"note: in the layer table but not workspace members (yet): {', '.join(missing)}")
    if violations:
        for line in violations:
            print(line)
        print(f"layers: {len(violations)} violation(s)")
        sys.exit(1)
    print(summary)


if __name__ == "__main__":
    main()
