//! Exports for people who do not use ROS (`palpate mcap export`, and `simulate
//! --vtu-every`): ParaView and pandas files.
//!
//! - **VTU series** ([`Frames`]): one `.vtu` file per frame (the deformed mesh, point
//!   data `displacement` and `velocity` (m, m/s); for the FEM materials cell data
//!   `stress`, the Cauchy stress tensor (Pa, row by row), and `von_mises` (Pa)), and a
//!   ParaView collection `session.pvd` listing them with their simulated time, so
//!   ParaView opens the whole series as one time-dependent data set.
//! - **CSV** ([`write_csv`]): `wrenches.csv`, `contacts.csv` and `events.csv`, one
//!   row per tool and tick (a `tool` column, the tidy form `pandas.read_csv` and
//!   `groupby("tool")` take), written through the `csv` crate.
//!
//! The CSV files are the recorded messages as they are. The frames need the state
//! (velocities, and every tetrahedron for the stress), which a recording holds only
//! as node positions: the export replays the session (the same code as `replay`)
//! and compares every output with the recording as `replay --verify` does, so a
//! frame is the recorded session's state or the export fails saying where the
//! replay diverges. Frames are written at the ticks that have a recorded mesh state.
//!
//! **Stress.** Per tetrahedron, `F = Ds Dm^-1` (deformed edge vectors times the
//! inverse rest ones), the material's first Piola-Kirchhoff stress `P(F)`
//! ([`crate::sim::fem::stress`], the rotation of the corotated material converged
//! from the identity), and the Cauchy stress `sigma = P F^T / det F`; von Mises
//! `sqrt(3/2 s:s)` of its deviator `s`. A tetrahedron with `det F = 0` gets NaN.
//! The springs material has no stress field and writes none.

use super::{replay_with, ReplayError, ReplayOptions};
use crate::bench::table::Table;
use crate::mesh::io::vtk::write_vtu_with_cells;
use crate::mesh::Vec3;
use crate::msgs::schema::from_cdr;
use crate::msgs::{ContactState, LoopEvent, WrenchStamped};
use crate::record::read::{read_file, Contents, ReadError};
use crate::record::{self, Topic, METADATA_NAME};
use crate::sim::fem::{self, FemMaterial, FemTets};
use crate::sim::Simulation;
use nalgebra::Matrix3;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Error of an export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Reading the recording.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The replay that rebuilds the frames.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// Writing an output file.
    #[error("{path}: {msg}")]
    Write {
        /// File.
        path: String,
        /// What.
        msg: String,
    },
    /// The recording lacks what the export needs.
    #[error("{path}: {msg}")]
    Invalid {
        /// File.
        path: String,
        /// What.
        msg: String,
    },
}

fn write_err(path: &Path, e: impl std::fmt::Display) -> ExportError {
    ExportError::Write {
        path: path.display().to_string(),
        msg: format!("{e:#}"),
    }
}

/// What to export.
#[derive(Debug, Clone, Default)]
pub struct ExportOptions {
    /// Folder for the VTU series and its `.pvd`.
    pub vtu: Option<PathBuf>,
    /// Folder for the CSV files.
    pub csv: Option<PathBuf>,
}

/// What an export wrote.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ExportReport {
    /// VTU frames written.
    pub frames: usize,
    /// The ParaView collection.
    pub pvd: Option<String>,
    /// Whether the frames carry the stress (FEM materials).
    pub stress: bool,
    /// Ticks replayed for the frames.
    pub ticks: u64,
    /// Each CSV file and its rows.
    pub csv: Vec<(String, usize)>,
}

/// A VTU series being written: its folder, the frames so far, and what the stress
/// needs (the FEM material and each tet's `Dm^-1`), prepared once.
pub struct Frames {
    dir: PathBuf,
    entries: Vec<(f64, String)>,
    fem: Option<(FemMaterial, FemTets)>,
    disp: Vec<Vec3>,
    stress: Vec<f64>,
    von_mises: Vec<f64>,
}

impl Frames {
    /// A series in `dir` (created) of `sim`'s mesh.
    pub fn new(dir: &Path, sim: &Simulation) -> Result<Frames, ExportError> {
        std::fs::create_dir_all(dir).map_err(|e| write_err(dir, e))?;
        Ok(Frames {
            dir: dir.to_path_buf(),
            entries: Vec::new(),
            fem: sim
                .params
                .fem
                .map(|m| (m, FemTets::prepare(&sim.model, &m))),
            disp: Vec::new(),
            stress: Vec::new(),
            von_mises: Vec::new(),
        })
    }

    /// Whether the frames carry the stress.
    pub fn has_stress(&self) -> bool {
        self.fem.is_some()
    }

    /// Frames written so far.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether no frame was written yet.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Writes `frame_<tick>.vtu` of `sim`'s current state.
    pub fn write(&mut self, sim: &Simulation, tick: u64) -> Result<(), ExportError> {
        let mesh = &sim.model.mesh;
        let x = &sim.state.x;
        self.disp.clear();
        self.disp
            .extend(x.iter().zip(&mesh.nodes).map(|(x, x0)| x - x0));
        let name = format!("frame_{tick:06}.vtu");
        let path = self.dir.join(&name);
        let points: [(&str, &[Vec3]); 2] =
            [("displacement", &self.disp), ("velocity", &sim.state.v)];
        match &self.fem {
            Some((material, tets)) => {
                cauchy_stress(
                    material,
                    tets,
                    &mesh.tets,
                    x,
                    &mut self.stress,
                    &mut self.von_mises,
                );
                write_vtu_with_cells(
                    mesh,
                    x,
                    &points,
                    &[
                        ("stress", 9, &self.stress),
                        ("von_mises", 1, &self.von_mises),
                    ],
                    &path,
                )
            }
            None => write_vtu_with_cells(mesh, x, &points, &[], &path),
        }
        .map_err(|e| write_err(&path, e))?;
        self.entries.push((sim.state.time, name));
        Ok(())
    }

    /// Writes `session.pvd`, the collection of the frames with their simulated
    /// times, and returns its path.
    pub fn finish(self) -> Result<PathBuf, ExportError> {
        let mut s = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
        );
        for (t, name) in &self.entries {
            s.push_str(&format!(
                "    <DataSet timestep=\"{t:?}\" group=\"\" part=\"0\" file=\"{name}\"/>\n"
            ));
        }
        s.push_str("  </Collection>\n</VTKFile>\n");
        let path = self.dir.join("session.pvd");
        std::fs::write(&path, s).map_err(|e| write_err(&path, e))?;
        Ok(path)
    }
}

/// The Cauchy stress of every tetrahedron (9 values each, row by row, into
/// `stress`) and its von Mises stress (into `von_mises`); see the module docs.
pub fn cauchy_stress(
    material: &FemMaterial,
    tets: &FemTets,
    nodes: &[[u32; 4]],
    x: &[Vec3],
    stress: &mut Vec<f64>,
    von_mises: &mut Vec<f64>,
) {
    stress.clear();
    von_mises.clear();
    for (((t, dm_inv), &stiffness), &k) in nodes
        .iter()
        .zip(&tets.dm_inv)
        .zip(&tets.stiffness)
        .zip(&tets.class)
    {
        let c = tets.materials[k as usize].c;
        let p = t.map(|k| x[k as usize]);
        let ds = Matrix3::from_columns(&[p[1] - p[0], p[2] - p[0], p[3] - p[0]]);
        let f = ds * dm_inv;
        let mut q = [1.0, 0.0, 0.0, 0.0];
        // Converge the rotation from the identity (the loop warm-starts it instead).
        fem::extract_rotation(&f, &mut q, 100);
        let (pk1, _, _) = fem::stress::<false>(material.model, &c, &f, &mut q);
        // A region's own Young's modulus scales its stress (its Poisson's ratio is in
        // its class's coefficients).
        let pk1 = pk1 * stiffness;
        let j = f.determinant();
        let sig = if j != 0.0 {
            pk1 * f.transpose() / j
        } else {
            Matrix3::repeat(f64::NAN)
        };
        for r in 0..3 {
            for col in 0..3 {
                stress.push(sig[(r, col)]);
            }
        }
        let sym = (sig + sig.transpose()) * 0.5;
        let dev = sym - Matrix3::identity() * (sym.trace() / 3.0);
        von_mises.push((1.5 * dev.norm_squared()).sqrt());
    }
}

/// Exports the recording at `path` (see the module docs).
pub fn export(path: &Path, opt: &ExportOptions) -> Result<ExportReport, ExportError> {
    let pstr = path.display().to_string();
    let invalid = |msg: String| ExportError::Invalid {
        path: pstr.clone(),
        msg,
    };
    if opt.vtu.is_none() && opt.csv.is_none() {
        return Err(invalid(
            "nothing to export: pass --vtu DIR, --csv DIR or both".into(),
        ));
    }
    let c = read_file(path)?;
    let meta = c.metadata(METADATA_NAME).ok_or_else(|| {
        invalid("no 'palpate' metadata: not a Palpate recording (export reads Palpate's own recordings)".into())
    })?;
    let (ns, names) = record::recorded_topics(meta);
    let mut report = ExportReport::default();
    if let Some(dir) = &opt.csv {
        report.csv = write_csv(&c, &pstr, &ns, &names, dir)?;
    }
    if let Some(dir) = &opt.vtu {
        let state_topic = record::topic_name(&ns, &names, Topic::MeshState);
        let id = c.channel_id(&state_topic).ok_or_else(|| {
            invalid(format!(
                "no {state_topic} channel: no mesh states to export frames of"
            ))
        })?;
        let ticks: BTreeSet<u64> = c
            .messages
            .iter()
            .filter(|m| m.channel == id)
            .map(|m| m.sequence as u64)
            .collect();
        if ticks.is_empty() {
            return Err(invalid(format!(
                "{state_topic} holds no message: no frames to export"
            )));
        }
        drop(c);
        let ropt = ReplayOptions {
            verify: true,
            overrides: Vec::new(),
            scene: None,
            map: Vec::new(),
            rate: None,
            record: None,
            no_viewer_topics: false,
        };
        let mut frames: Option<Frames> = None;
        let r = replay_with(path, &ropt, |s| {
            if !ticks.contains(&s.tick) {
                return Ok(());
            }
            let f = match frames.as_mut() {
                Some(f) => f,
                None => frames.insert(Frames::new(dir, &s.sc.sim).map_err(|e| e.to_string())?),
            };
            f.write(&s.sc.sim, s.tick).map_err(|e| e.to_string())
        })?;
        if let Some(d) = &r.divergence {
            return Err(invalid(format!(
                "the replay that rebuilds the frames diverges from the recording at {d}: the frames would not be the recorded session (exported {} frames before it)",
                frames.as_ref().map_or(0, |f| f.len())
            )));
        }
        report.ticks = r.ticks;
        if let Some(f) = frames {
            report.frames = f.len();
            report.stress = f.has_stress();
            report.pvd = Some(f.finish()?.display().to_string());
        }
    }
    Ok(report)
}

/// Writes `wrenches.csv`, `contacts.csv` and `events.csv` of the recorded messages
/// into `dir`; returns each file with its rows.
fn write_csv(
    c: &Contents,
    pstr: &str,
    ns: &str,
    names: &[String],
    dir: &Path,
) -> Result<Vec<(String, usize)>, ExportError> {
    let bad = |topic: &str, log_time: u64, e: &dyn std::fmt::Display| ExportError::Invalid {
        path: pstr.into(),
        msg: format!("{topic}: the message at log time {log_time} does not decode: {e}"),
    };
    let mut out = Vec::new();
    let f = |v: f64| v.to_string();
    // Wrenches, every tool, in log order.
    let path = dir.join("wrenches.csv");
    let mut w = Table::create(&path, "tick,log_time_ns,stamp_s,tool,fx,fy,fz,tx,ty,tz")
        .map_err(|e| write_err(&path, e))?;
    let mut rows = 0;
    for (k, name) in names.iter().enumerate() {
        let topic = record::topic_name(ns, names, Topic::Wrench(k));
        let Some(id) = c.channel_id(&topic) else {
            continue;
        };
        for m in c.messages.iter().filter(|m| m.channel == id) {
            let x: WrenchStamped = from_cdr(&m.data).map_err(|e| bad(&topic, m.log_time, &e))?;
            let (fo, tq) = (x.wrench.force, x.wrench.torque);
            w.row([
                m.sequence.to_string(),
                m.log_time.to_string(),
                f(x.header.stamp.secs()),
                name.clone(),
                f(fo.x),
                f(fo.y),
                f(fo.z),
                f(tq.x),
                f(tq.y),
                f(tq.z),
            ])
            .map_err(|e| write_err(&path, e))?;
            rows += 1;
        }
    }
    w.finish().map_err(|e| write_err(&path, e))?;
    out.push((path.display().to_string(), rows));
    // Contacts: one row per tool and mesh tick.
    let path = dir.join("contacts.csv");
    let mut w = Table::create(
        &path,
        "tick,time_s,tool,active,contact_points,depth_m,fx,fy,fz,tx,ty,tz,max_force",
    )
    .map_err(|e| write_err(&path, e))?;
    let topic = record::topic_name(ns, names, Topic::Contacts);
    let mut rows = 0;
    if let Some(id) = c.channel_id(&topic) {
        for m in c.messages.iter().filter(|m| m.channel == id) {
            let x: ContactState = from_cdr(&m.data).map_err(|e| bad(&topic, m.log_time, &e))?;
            for t in &x.tools {
                w.row([
                    x.tick.to_string(),
                    f(x.header.stamp.secs()),
                    t.name.clone(),
                    t.active.to_string(),
                    t.contact_points.to_string(),
                    f(t.depth),
                    f(t.force.x),
                    f(t.force.y),
                    f(t.force.z),
                    f(t.torque.x),
                    f(t.torque.y),
                    f(t.torque.z),
                    f(t.max_force),
                ])
                .map_err(|e| write_err(&path, e))?;
                rows += 1;
            }
        }
    }
    w.finish().map_err(|e| write_err(&path, e))?;
    out.push((path.display().to_string(), rows));
    // Loop events.
    let path = dir.join("events.csv");
    let mut w = Table::create(
        &path,
        "tick,log_time_ns,kind,tool,stamp_s,x,y,z,qx,qy,qz,qw,parameter,value",
    )
    .map_err(|e| write_err(&path, e))?;
    let topic = record::topic_name(ns, names, Topic::Events);
    let mut rows = 0;
    if let Some(id) = c.channel_id(&topic) {
        for m in c.messages.iter().filter(|m| m.channel == id) {
            let e = LoopEvent::from_cdr(&m.data).map_err(|e| bad(&topic, m.log_time, &e))?;
            let kind = match e.kind {
                LoopEvent::POSE => "pose",
                LoopEvent::RETRACT => "retract",
                LoopEvent::RESET => "reset",
                LoopEvent::PAUSE => "pause",
                LoopEvent::RESUME => "resume",
                LoopEvent::PARAMETER => "parameter",
                k => {
                    return Err(ExportError::Invalid {
                        path: pstr.into(),
                        msg: format!(
                            "{topic}: tick {}: loop event kind {k} is not one of 0 to 5",
                            e.tick
                        ),
                    })
                }
            };
            let (p, q) = (e.pose.pose.position, e.pose.pose.orientation);
            w.row([
                e.tick.to_string(),
                m.log_time.to_string(),
                kind.to_string(),
                e.tool.clone(),
                f(e.pose.header.stamp.secs()),
                f(p.x),
                f(p.y),
                f(p.z),
                f(q.x),
                f(q.y),
                f(q.z),
                f(q.w),
                e.parameter.clone(),
                if e.kind == LoopEvent::PARAMETER {
                    f(e.value)
                } else {
                    String::new()
                },
            ])
            .map_err(|e| write_err(&path, e))?;
            rows += 1;
        }
    }
    w.finish().map_err(|e| write_err(&path, e))?;
    out.push((path.display().to_string(), rows));
    Ok(out)
}
