//! `palpate`: the command-line front end. See `palpate --help` and the README.

use anyhow::Context;
use clap::{Parser, Subcommand};
use palpate::app::simulate::{self, SimulateOptions};
use palpate::mesh::{io, quality};
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "palpate",
    version,
    about = "Real-time soft-tissue simulation: nonlinear mass-spring with position constraints, tool contact and haptic forces"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scene headless and report.
    Simulate {
        /// Scene file (YAML).
        #[arg(long)]
        scene: PathBuf,
        /// Steps to run.
        #[arg(long, default_value_t = 1000)]
        steps: u64,
        /// Write the JSON report here (it is also printed).
        #[arg(long)]
        report: Option<PathBuf>,
        /// Write the tool force time series (t, fx, fy, fz, tx, ty, tz, depth, tool).
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write a .vtu frame every K steps.
        #[arg(long, value_name = "K", default_value_t = 0)]
        vtu_every: u64,
        /// Folder for the .vtu frames.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Mesh tools.
    Mesh {
        #[command(subcommand)]
        cmd: MeshCmd,
    },
}

#[derive(Subcommand)]
enum MeshCmd {
    /// Counts, volume, edge lengths and quality of a mesh file.
    Info {
        /// .msh, .node/.ele, .vtk or .vtu
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Generate a box grid or an organ-like blob and write it (SI metres).
    Generate {
        /// `box` or `blob`.
        kind: String,
        /// Box: size x y z (m); blob: semi-axes (m).
        #[arg(long, value_delimiter = ',', num_args = 1.., default_values_t = [0.04, 0.03, 0.02])]
        size: Vec<f64>,
        /// Box: cells along x y z; blob: cells per axis (first value).
        #[arg(long, value_delimiter = ',', num_args = 1.., default_values_t = [7])]
        cells: Vec<usize>,
        /// Blob bend.
        #[arg(long, default_value_t = 0.2)]
        bend: f64,
        /// Tetrahedra per box cell (5 or 6).
        #[arg(long, default_value_t = 6)]
        split: u8,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Convert between formats (by extension).
    Convert {
        /// Input mesh.
        input: PathBuf,
        /// Output mesh.
        output: PathBuf,
        /// Write Gmsh .msh as binary.
        #[arg(long)]
        binary: bool,
    },
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Simulate {
            scene,
            steps,
            report,
            csv,
            vtu_every,
            out,
        } => {
            let mut sc = palpate::scene::load(&scene)?;
            let opt = SimulateOptions {
                steps,
                vtu_every,
                out_dir: out,
                csv,
                progress: std::io::stderr().is_terminal(),
            };
            let r = simulate::run(&mut sc, &opt)?;
            let text = serde_json::to_string_pretty(&r)?;
            if let Some(p) = report {
                std::fs::write(&p, &text).with_context(|| format!("writing {}", p.display()))?;
            }
            println!("{text}");
            if !r.finite {
                anyhow::bail!("the simulation produced a non-finite state");
            }
        }
        Cmd::Mesh {
            cmd: MeshCmd::Info { file, json },
        } => {
            let m = io::read(&file)?;
            let s = quality::stats(&m);
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                println!("{}", file.display());
                println!(
                    "  nodes {}  tetrahedra {}  edges {}  surface triangles {}  surface nodes {}",
                    s.nodes, s.tets, s.edges, s.surface_triangles, s.surface_nodes
                );
                println!(
                    "  volume {:.6e} m^3 (from surface {:.6e}); surface Euler characteristic {}",
                    s.volume, s.surface_volume, s.euler_characteristic
                );
                println!(
                    "  bounds [{:.4e}, {:.4e}, {:.4e}] .. [{:.4e}, {:.4e}, {:.4e}]",
                    s.bounds_min[0],
                    s.bounds_min[1],
                    s.bounds_min[2],
                    s.bounds_max[0],
                    s.bounds_max[1],
                    s.bounds_max[2]
                );
                println!(
                    "  edge length min {:.4e}  mean {:.4e}  max {:.4e} m",
                    s.edge_min, s.edge_mean, s.edge_max
                );
                println!("  dihedral angle min {:.2} max {:.2} deg; aspect ratio max {:.3} mean {:.3}; inverted {}", s.min_dihedral_deg, s.max_dihedral_deg, s.max_aspect_ratio, s.mean_aspect_ratio, s.inverted);
                if s.flipped_on_read {
                    println!("  note: every tetrahedron had negative orientation in the file and was flipped on read");
                }
            }
        }
        Cmd::Mesh {
            cmd:
                MeshCmd::Generate {
                    kind,
                    size,
                    cells,
                    bend,
                    split,
                    out,
                },
        } => {
            use palpate::mesh::generate::{blob, box_grid, CellSplit};
            use palpate::mesh::Vec3;
            if size.len() != 3 {
                anyhow::bail!("--size takes 3 values x,y,z");
            }
            let sz = Vec3::new(size[0], size[1], size[2]);
            let m = match kind.as_str() {
                "box" => {
                    let c = match cells.as_slice() {
                        [n] => [*n; 3],
                        [a, b, c] => [*a, *b, *c],
                        _ => anyhow::bail!("--cells takes 1 or 3 values"),
                    };
                    let split = match split {
                        5 => CellSplit::Five,
                        6 => CellSplit::Six,
                        s => anyhow::bail!("--split {s}: expected 5 or 6"),
                    };
                    box_grid(Vec3::zeros(), sz, c, split)?
                }
                "blob" => blob(cells[0], sz, bend)?,
                k => anyhow::bail!("unknown generator '{k}' (expected box or blob)"),
            };
            io::write(&m, &out, None)?;
            eprintln!(
                "wrote {} ({} nodes, {} tetrahedra)",
                out.display(),
                m.nodes.len(),
                m.tets.len()
            );
        }
        Cmd::Mesh {
            cmd:
                MeshCmd::Convert {
                    input,
                    output,
                    binary,
                },
        } => {
            let m = io::read(&input)?;
            let fmt = io::MeshFormat::from_path(&output)?;
            let fmt = if binary && fmt == io::MeshFormat::Msh {
                io::MeshFormat::MshBinary
            } else {
                fmt
            };
            io::write(&m, &output, Some(fmt))?;
            eprintln!(
                "wrote {} ({} nodes, {} tetrahedra)",
                output.display(),
                m.nodes.len(),
                m.tets.len()
            );
        }
    }
    Ok(())
}
