#!/usr/bin/env python3
"""Fails when `cargo test --release --workspace` would build a dependency with other features than
`cargo build --release --bin weldvision` does.

`./scripts/run` builds the binary; `scripts/test` then builds the test suite in the same profile
to reuse that build. Cargo unifies the features of the dev-dependencies (reqwest, tempfile,
proptest) into the crates they share with the binary, and a crate whose features differ is built
twice, with everything above it: one extra feature of `getrandom` rebuilds most of Rerun. The
binary's Cargo.toml asks for those features itself; this check names what it must add when a
dependency change makes the two resolutions drift apart.
"""
import subprocess
import sys


def features(args):
    out = subprocess.run(
        ["cargo", "tree", "--prefix", "none", "-f", "{p}|{f}", *args],
        check=True, capture_output=True, text=True,
    ).stdout
    found = {}
    for line in out.splitlines():
        if "|" not in line:
            continue
        package, feats = line.split("|", 1)
        feats = feats.replace("(*)", "").strip()
        # A package built for the host (build scripts, proc macros) and for the target appears
        # twice; the union of its features is compared.
        found.setdefault(package.replace("(*)", "").strip(), set()).update(
            f for f in feats.split(",") if f
        )
    return found


def drift(build, test):
    """Per package both builds use, the features only the test build turns on."""
    return {
        p: sorted(test[p] - f)
        for p, f in build.items()
        if p in test and test[p] - f
    }


def main():
    if "--self-test" in sys.argv:
        build = {"a v1": {"x"}, "b v1": set(), "c v1": {"y"}}
        test = {"a v1": {"x"}, "b v1": {"z"}, "c v1": {"y"}, "d v1": {"q"}}
        assert drift(build, test) == {"b v1": ["z"]}, drift(build, test)
        assert drift(build, build) == {}
        print("check_features self-test: ok")
        return 0
    build = features(["-p", "weldvision", "-e", "normal,build"])
    test = features(["--workspace", "-e", "normal,build,dev"])
    extra = drift(build, test)
    if not extra:
        print(f"features: the binary and the test suite resolve {len(build)} shared packages alike")
        return 0
    print("the test suite turns on features the binary's build does not; each one rebuilds that")
    print("crate and everything above it. Add them to service/server/Cargo.toml [dependencies]:")
    for p, f in sorted(extra.items()):
        print(f"  {p}: {', '.join(f)}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
