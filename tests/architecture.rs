//! The dependency rules of ARCHITECTURE.md, checked on the sources: the core names none of the simulator's,
//! the viewer's or the command line's crates, the simulator none of the command line's, and the core's
//! top-level modules import each other without a circle.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every `.rs` file below `dir`.
fn sources(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(sources(&path));
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
    out.sort();
    out
}

/// The code of a source file: before its test module, without comment lines.
fn code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let text = text.split("#[cfg(test)]").next().unwrap_or_default();
    text.lines().filter(|l| !l.trim_start().starts_with("//")).collect::<Vec<_>>().join("\n")
}

fn uses_crate(code: &str, name: &str) -> bool {
    code.contains(&format!("{name}::")) || code.contains(&format!("use {name}"))
}

#[test]
fn the_core_and_the_simulator_import_only_downwards() {
    let forbidden_in_core = ["rapier3d", "wgpu", "rerun", "clap", "millpose_sim", "urdf_rs", "plotters"];
    for path in sources(&root().join("core/src")) {
        let code = code(&path);
        for name in forbidden_in_core {
            assert!(!uses_crate(&code, name), "{} uses {name}", path.display());
        }
    }
    for path in sources(&root().join("sim/src")) {
        let code = code(&path);
        for name in ["rerun", "clap", "plotters", "indicatif"] {
            assert!(!uses_crate(&code, name), "{} uses {name}", path.display());
        }
    }
    let manifest = std::fs::read_to_string(root().join("core/Cargo.toml")).unwrap();
    for name in ["rapier3d", "wgpu", "rerun", "clap", "millpose-sim"] {
        assert!(!manifest.contains(&format!("\n{name}")), "core/Cargo.toml depends on {name}");
    }
}

#[test]
fn the_cores_modules_import_each_other_without_a_circle() {
    let src = root().join("core/src");
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for path in sources(&src) {
        let relative = path.strip_prefix(&src).unwrap();
        let first = relative.components().next().unwrap().as_os_str().to_string_lossy().to_string();
        let module = first.trim_end_matches(".rs").to_string();
        if module == "lib" {
            continue;
        }
        let code = code(&path);
        let imports = graph.entry(module.clone()).or_default();
        for (at, _) in code.match_indices("crate::") {
            let rest = &code[at + "crate::".len()..];
            let name: String = rest.chars().take_while(|c| c.is_ascii_lowercase() || *c == '_').collect();
            if !name.is_empty() && name != module {
                imports.insert(name);
            }
        }
    }
    // Depth-first search for a back edge.
    fn visit(
        node: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        match state.get(node) {
            Some(2) => return None,
            Some(1) => {
                let start = path.iter().position(|n| n == node).unwrap_or(0);
                return Some(path[start..].to_vec());
            }
            _ => {}
        }
        state.insert(node.to_string(), 1);
        path.push(node.to_string());
        for next in graph.get(node).into_iter().flatten() {
            if let Some(circle) = visit(next, graph, state, path) {
                return Some(circle);
            }
        }
        path.pop();
        state.insert(node.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    assert!(graph.len() > 15, "{graph:?}");
    for node in graph.keys() {
        let circle = visit(node, &graph, &mut state, &mut Vec::new());
        assert!(circle.is_none(), "the core's modules import each other in a circle: {circle:?}");
    }
}
