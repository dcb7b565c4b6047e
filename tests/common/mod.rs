//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod counting;

use palpate::contact::ContactWorld;
use palpate::mesh::generate::{blob, box_grid, CellSplit};
use palpate::mesh::{TetMesh, Vec3};
use palpate::model::{FixedSelector, MassSpec, Model};
use palpate::sim::forces::SpringLaw;
use palpate::sim::{Params, Simulation};
use std::path::PathBuf;

/// Runs the `palpate` binary in the repository root, as a user would.
pub fn palpate(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_palpate"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap()
}

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A bundled scene path.
pub fn scene(name: &str) -> PathBuf {
    root()
        .join("launch_configs/scenes")
        .join(format!("{name}.yaml"))
}

/// A small free blob.
pub fn small_blob() -> TetMesh {
    blob(3, Vec3::new(0.02, 0.015, 0.01), 0.1).unwrap()
}

/// A small box.
pub fn small_box() -> TetMesh {
    box_grid(
        Vec3::zeros(),
        Vec3::new(0.02, 0.01, 0.01),
        [4, 2, 2],
        CellSplit::Six,
    )
    .unwrap()
}

/// A simulation without tools.
pub fn sim(mesh: TetMesh, fixed: &[FixedSelector], params: Params) -> Simulation {
    let model = Model::new(mesh, MassSpec::Density(1000.0), fixed).unwrap();
    let contact = ContactWorld::new(
        vec![],
        &model.mesh.surface,
        &model.mesh.surface_nodes,
        &model.mesh.nodes,
        1.0,
    );
    Simulation::new(model, params, contact)
}

/// A deterministic pseudo-random sequence in [-1, 1) (xorshift).
pub struct Rng(pub u64);
impl Rng {
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
    pub fn vec(&mut self) -> Vec3 {
        Vec3::new(self.next(), self.next(), self.next())
    }
}

/// Linear springs of stiffness `k`.
pub fn linear(k: f64) -> SpringLaw {
    SpringLaw::Linear { k }
}

/// Reads a CSV file strictly: a header, then rows of exactly as many fields (quoting
/// as RFC 4180), every field valid UTF-8. Panics naming the file and the line where
/// it is not. Returns the header and the rows.
pub fn strict_csv(path: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::ReaderBuilder::new()
        .flexible(false)
        .has_headers(true)
        .from_path(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let header: Vec<String> = r
        .headers()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .iter()
        .map(str::to_string)
        .collect();
    assert!(
        header.iter().all(|h| !h.is_empty()),
        "{}: an empty column name in {header:?}",
        path.display()
    );
    let rows = r
        .records()
        .map(|rec| {
            let rec = rec.unwrap_or_else(|e| panic!("{}: not valid CSV: {e}", path.display()));
            rec.iter().map(str::to_string).collect()
        })
        .collect();
    (header, rows)
}
