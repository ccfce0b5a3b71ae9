//! Embeds the shipped models (`data/models/shipped/NAME.json` + `NAME.safetensors`)
//! into the binary, so that a fresh clone forecasts with no download.

use std::fmt::Write;
use std::path::Path;

fn main() {
    let dir = Path::new("data/models/shipped");
    println!("cargo:rerun-if-changed={}", dir.display());
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            let name = p.file_stem()?.to_str()?.to_string();
            (p.extension()? == "json" && p.with_extension("safetensors").is_file()).then_some(name)
        })
        .collect();
    names.sort();
    // Paths relative to the crate being compiled (`env!` expands then), not absolute
    // paths of the checkout that ran this script: a target folder shared by several
    // checkouts (CI's clone and the working tree) may reuse this output.
    let mut code = String::from("/// (name, settings JSON, safetensors) of every shipped model.\n");
    code.push_str("pub static SHIPPED: &[(&str, &str, &[u8])] = &[\n");
    for n in &names {
        let base = format!("/{}/{n}", dir.display());
        let _ = writeln!(
            code,
            "    ({n:?}, include_str!(concat!(env!(\"CARGO_MANIFEST_DIR\"), {:?})), \
             include_bytes!(concat!(env!(\"CARGO_MANIFEST_DIR\"), {:?}))),",
            format!("{base}.json"),
            format!("{base}.safetensors")
        );
    }
    code.push_str("];\n");
    let out = Path::new(&std::env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("shipped_models.rs");
    std::fs::write(out, code).expect("OUT_DIR is writable");
}
