//! TetGen `.node` / `.ele` pairs. Either path may be given; the other is found by
//! changing the extension. Comments (`#`) and blank lines are ignored; the first
//! index of the `.node` file sets the numbering base (0 or 1). Second-order `.ele`
//! files (10 nodes per tetrahedron) keep their four corners.

use super::{io_err, parse_err};
use crate::mesh::{MeshError, TetMesh, Vec3};
use std::io::Write;
use std::path::Path;

/// Non-comment, non-blank lines with their 1-based line numbers.
fn lines(path: &Path) -> Result<Vec<(usize, Vec<String>)>, MeshError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    Ok(text
        .lines()
        .enumerate()
        .filter_map(|(i, l)| {
            let l = l.split('#').next().unwrap_or("");
            let toks: Vec<String> = l.split_whitespace().map(str::to_string).collect();
            (!toks.is_empty()).then_some((i + 1, toks))
        })
        .collect())
}

fn num<T: std::str::FromStr>(
    path: &Path,
    line: usize,
    tok: Option<&String>,
    what: &str,
) -> Result<T, MeshError> {
    let tok = tok.ok_or_else(|| parse_err(path, line, format!("missing {what}")))?;
    tok.parse().map_err(|_| {
        parse_err(
            path,
            line,
            format!("{what} '{tok}' is not a number of the expected kind"),
        )
    })
}

/// Reads a `.node` / `.ele` pair.
pub fn read(path: &Path) -> Result<TetMesh, MeshError> {
    let node_path = path.with_extension("node");
    let ele_path = path.with_extension("ele");
    let nl = lines(&node_path)?;
    let (hl, h) = nl
        .first()
        .ok_or_else(|| parse_err(&node_path, 1, "empty .node file"))?;
    let count: usize = num(&node_path, *hl, h.first(), "number of points")?;
    let dim: usize = num(&node_path, *hl, h.get(1), "dimension")?;
    if dim != 3 {
        return Err(parse_err(
            &node_path,
            *hl,
            format!("dimension {dim} (only 3 is supported)"),
        ));
    }
    if nl.len() - 1 < count {
        return Err(parse_err(
            &node_path,
            nl.last().map_or(1, |l| l.0),
            format!("header says {count} points, file has {}", nl.len() - 1),
        ));
    }
    let mut base = 0usize;
    let mut nodes = Vec::with_capacity(count);
    for (k, (ln, t)) in nl[1..=count].iter().enumerate() {
        let idx: usize = num(&node_path, *ln, t.first(), "point index")?;
        if k == 0 {
            base = idx;
            if base > 1 {
                return Err(parse_err(
                    &node_path,
                    *ln,
                    format!("first point index {idx} (expected 0 or 1)"),
                ));
            }
        }
        if idx != k + base {
            return Err(parse_err(
                &node_path,
                *ln,
                format!("point index {idx}, expected {}", k + base),
            ));
        }
        nodes.push(Vec3::new(
            num(&node_path, *ln, t.get(1), "x")?,
            num(&node_path, *ln, t.get(2), "y")?,
            num(&node_path, *ln, t.get(3), "z")?,
        ));
    }
    let el = lines(&ele_path)?;
    let (hl, h) = el
        .first()
        .ok_or_else(|| parse_err(&ele_path, 1, "empty .ele file"))?;
    let count: usize = num(&ele_path, *hl, h.first(), "number of tetrahedra")?;
    let per: usize = num(&ele_path, *hl, h.get(1), "nodes per tetrahedron")?;
    if per != 4 && per != 10 {
        return Err(parse_err(
            &ele_path,
            *hl,
            format!("{per} nodes per tetrahedron (expected 4 or 10)"),
        ));
    }
    if el.len() - 1 < count {
        return Err(parse_err(
            &ele_path,
            el.last().map_or(1, |l| l.0),
            format!("header says {count} tetrahedra, file has {}", el.len() - 1),
        ));
    }
    // TetGen's region attribute (`-A`): the first attribute of each tetrahedron.
    let attrs: usize = match h.get(2) {
        Some(_) => num(&ele_path, *hl, h.get(2), "number of attributes")?,
        None => 0,
    };
    let mut tets = Vec::with_capacity(count);
    let mut regions = Vec::with_capacity(if attrs > 0 { count } else { 0 });
    for (ln, t) in &el[1..=count] {
        if attrs > 0 {
            let a: f64 = num(&ele_path, *ln, t.get(per + 1), "region attribute")?;
            if !(a >= 0.0 && a <= i32::MAX as f64 && a.fract() == 0.0) {
                return Err(parse_err(
                    &ele_path,
                    *ln,
                    format!("region attribute {a} is not a whole number in 0..=2^31-1"),
                ));
            }
            regions.push(a as u32);
        }
        let mut tet = [0u32; 4];
        for (k, slot) in tet.iter_mut().enumerate() {
            let v: usize = num(&ele_path, *ln, t.get(k + 1), "node index")?;
            if v < base {
                return Err(parse_err(
                    &ele_path,
                    *ln,
                    format!("node index {v} is below the numbering base {base}"),
                ));
            }
            // An index past u32 would wrap onto a real node: out of range instead.
            *slot = u32::try_from(v - base).map_err(|_| {
                parse_err(
                    &ele_path,
                    *ln,
                    format!("node index {v} is out of range ({} points)", nodes.len()),
                )
            })?;
        }
        tets.push(tet);
    }
    let name = ele_path.display().to_string();
    let mesh = TetMesh::new(nodes, tets, &name)?;
    if attrs > 0 {
        mesh.with_regions(regions, &name)
    } else {
        Ok(mesh)
    }
}

/// Writes `stem.node` and `stem.ele` (0-based, no boundary markers; the regions, if
/// the mesh has them, as the one attribute of each tetrahedron, as TetGen's `-A`).
pub fn write(mesh: &TetMesh, path: &Path) -> Result<(), MeshError> {
    let np = path.with_extension("node");
    let ep = path.with_extension("ele");
    let w =
        |p: &Path, body: &dyn Fn(&mut dyn Write) -> std::io::Result<()>| -> Result<(), MeshError> {
            let f = std::fs::File::create(p).map_err(|e| io_err(p, e))?;
            let mut w = std::io::BufWriter::new(f);
            body(&mut w)
                .and_then(|_| w.flush())
                .map_err(|e| io_err(p, e))
        };
    w(&np, &|w| {
        writeln!(w, "{} 3 0 0", mesh.nodes.len())?;
        for (i, p) in mesh.nodes.iter().enumerate() {
            writeln!(w, "{i} {:?} {:?} {:?}", p.x, p.y, p.z)?;
        }
        Ok(())
    })?;
    w(&ep, &|w| {
        let tagged = mesh.has_regions();
        writeln!(w, "{} 4 {}", mesh.tets.len(), tagged as u8)?;
        for (i, (t, r)) in mesh.tets.iter().zip(&mesh.regions).enumerate() {
            if tagged {
                writeln!(w, "{i} {} {} {} {} {r}", t[0], t[1], t[2], t[3])?;
            } else {
                writeln!(w, "{i} {} {} {} {}", t[0], t[1], t[2], t[3])?;
            }
        }
        Ok(())
    })
}
