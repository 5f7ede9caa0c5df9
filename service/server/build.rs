//! Build step: the dashboard's front-end. The npm packages in web/ (uPlot) are installed from the
//! lock file when missing, so the binary can embed them and serve them with no CDN.

use std::path::Path;
use std::process::Command;

fn main() {
    web_packages();
}

fn web_packages() {
    // At run time, not `env!`: the compiled build script is reused by clones at other paths.
    let manifest = std::env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| ".".into());
    let web = Path::new(&manifest).join("../../web");
    println!(
        "cargo:rerun-if-changed={}",
        web.join("package-lock.json").display()
    );
    let uplot = web.join("node_modules/uplot/dist/uPlot.iife.min.js");
    println!("cargo:rerun-if-changed={}", uplot.display());
    if uplot.exists() {
        return;
    }
    let status = Command::new("npm")
        .args(["ci", "--no-audit", "--no-fund", "--ignore-scripts"])
        .current_dir(&web)
        .status();
    match status {
        Ok(s) if s.success() && uplot.exists() => {}
        Ok(s) => panic!(
            "`npm ci` in {} failed ({s}); the dashboard needs its npm packages: run it by hand (it needs the npm registry once)",
            web.display()
        ),
        Err(e) => panic!(
            "npm was not found ({e}); install Node.js and npm (scripts/install-deps does), then build again"
        ),
    }
}
