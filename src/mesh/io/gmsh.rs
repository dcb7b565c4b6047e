//! Gmsh MSH 4.1, ASCII and binary.
//!
//! Read: `$MeshFormat`, `$Entities`, `$Nodes` and `$Elements`; every other section
//! (`$PhysicalNames`, ...) is skipped. Node tags may be sparse; they are renumbered
//! densely in file order. Element type 4 (4-node tetrahedron) is kept, in element
//! tag order, others are skipped. Each tetrahedron's region
//! ([`TetMesh::regions`]) is the first physical tag of its volume entity
//! (`$Entities`), 0 where the entity has none.
//!
//! Write: one volume entity per region, each region with a physical group of its
//! tag (named `region_<tag>`), so Gmsh, meshio and ParaView see the regions; a mesh
//! without regions is one entity and no physical group. Binary files must use 8-byte `size_t` (Gmsh's default); byte order is
//! detected from the file's endianness marker.
//!
//! Every count the file declares is checked, before anything is allocated for it,
//! against what the rest of the file can hold (an ASCII node takes at least
//! [`MIN_ASCII_NODE_BYTES`], a binary one 32 bytes) and against
//! [`crate::mesh::MAX_NODES`] / [`crate::mesh::MAX_TETS`].

/// The fewest bytes an ASCII node takes: its tag line (`1\n`) and its coordinates
/// (`0 0 0\n`).
pub const MIN_ASCII_NODE_BYTES: u64 = 8;

use super::{io_err, parse_err};
use crate::mesh::{check_nodes, check_tets, MeshError, TetMesh, Vec3};
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
    /// Lines consumed by `line()` so far (binary payloads do not advance it).
    lines: usize,
    path: &'a Path,
    big_endian: bool,
}

impl<'a> Cursor<'a> {
    fn line_no(&self) -> usize {
        self.lines + 1
    }
    fn err(&self, msg: impl Into<String>) -> MeshError {
        parse_err(self.path, self.line_no(), msg)
    }
    /// `path:line` of the line last read (where a count was declared).
    fn here(&self) -> String {
        format!("{}:{}", self.path.display(), self.lines.max(1))
    }
    /// Bytes not yet read.
    fn remaining(&self) -> u64 {
        (self.data.len() - self.pos) as u64
    }
    /// `Err(TooLarge)` unless `count` items of at least `bytes_each` fit in the rest of
    /// the file, and the limit `check` (node or tetrahedron count) holds.
    fn check_count(
        &self,
        what: &str,
        count: u64,
        bytes_each: u64,
        check: fn(&str, &str, u64) -> Result<(), MeshError>,
    ) -> Result<(), MeshError> {
        check(&self.here(), what, count)?;
        let room = self.remaining() / bytes_each;
        if count > room {
            return Err(MeshError::TooLarge {
                source_name: self.here(),
                what: what.to_string(),
                count,
                limit: format!(
                    "the {room} that the {} bytes before the file ends can hold",
                    self.remaining()
                ),
            });
        }
        Ok(())
    }
    /// Next line without its end (CR LF or LF), or None at the end.
    fn line(&mut self) -> Option<&'a str> {
        if self.pos >= self.data.len() {
            return None;
        }
        let rest = &self.data[self.pos..];
        let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
        self.pos += (end + 1).min(rest.len());
        self.lines += 1;
        let l = &rest[..end];
        let l = l.strip_suffix(b"\r").unwrap_or(l);
        Some(std::str::from_utf8(l).unwrap_or("\u{fffd}"))
    }
    fn expect_line(&mut self, what: &str) -> Result<&'a str, MeshError> {
        self.line()
            .ok_or_else(|| self.err(format!("file ends where {what} was expected")))
    }
    fn bytes(&mut self, n: usize, what: &str) -> Result<&'a [u8], MeshError> {
        if self.pos + n > self.data.len() {
            return Err(self.err(format!(
                "binary data ends inside {what} (byte {})",
                self.pos
            )));
        }
        let b = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(b)
    }
    fn i32(&mut self, what: &str) -> Result<i32, MeshError> {
        let b: [u8; 4] = self.bytes(4, what)?.try_into().unwrap();
        Ok(if self.big_endian {
            i32::from_be_bytes(b)
        } else {
            i32::from_le_bytes(b)
        })
    }
    fn u64(&mut self, what: &str) -> Result<u64, MeshError> {
        let b: [u8; 8] = self.bytes(8, what)?.try_into().unwrap();
        Ok(if self.big_endian {
            u64::from_be_bytes(b)
        } else {
            u64::from_le_bytes(b)
        })
    }
    fn f64(&mut self, what: &str) -> Result<f64, MeshError> {
        Ok(f64::from_bits(self.u64(what)?))
    }
    fn skip_section(&mut self, name: &str) -> Result<(), MeshError> {
        let end = format!("$End{name}");
        let hay = &self.data[self.pos..];
        let found = hay.windows(end.len()).position(|w| w == end.as_bytes());
        match found {
            Some(off) => {
                self.lines += hay[..off].iter().filter(|&&b| b == b'\n').count();
                self.pos += off;
                self.line();
                Ok(())
            }
            None => Err(self.err(format!("section ${name} has no {end}"))),
        }
    }
}

fn nums<T: std::str::FromStr>(
    c: &Cursor,
    line: &str,
    n: usize,
    what: &str,
) -> Result<Vec<T>, MeshError> {
    let v: Result<Vec<T>, _> = line.split_whitespace().map(|t| t.parse::<T>()).collect();
    match v {
        Ok(v) if v.len() >= n => Ok(v),
        _ => Err(parse_err(
            c.path,
            c.line_no() - 1,
            format!("expected {n} numbers ({what}), found '{line}'"),
        )),
    }
}

/// Reads a Gmsh 4.1 file (ASCII or binary).
pub fn read(path: &Path) -> Result<TetMesh, MeshError> {
    let data = std::fs::read(path).map_err(|e| io_err(path, e))?;
    parse(&data, path)
}

/// Parses the bytes of a Gmsh 4.1 file; `path` is quoted in errors (the fuzz
/// target's entry point).
pub fn parse(data: &[u8], path: &Path) -> Result<TetMesh, MeshError> {
    let mut c = Cursor {
        data,
        pos: 0,
        lines: 0,
        path,
        big_endian: false,
    };
    let mut binary = false;
    let mut seen_format = false;
    let mut nodes: Vec<Vec3> = Vec::new();
    let mut tag_index: HashMap<u64, u32> = HashMap::new();
    let mut raw_tets: Vec<RawTet> = Vec::new();
    let mut physical: HashMap<i32, u32> = HashMap::new();
    while let Some(l) = c.line() {
        let l = l.trim();
        if l.is_empty() {
            continue;
        }
        let Some(section) = l.strip_prefix('$') else {
            return Err(parse_err(
                path,
                c.line_no() - 1,
                format!("expected a section header like $Nodes, found '{l}'"),
            ));
        };
        match section {
            "MeshFormat" => {
                let h = c.expect_line("the format line")?;
                let f: Vec<&str> = h.split_whitespace().collect();
                if f.len() < 3 {
                    return Err(c.err(format!("bad $MeshFormat line '{h}'")));
                }
                if !f[0].starts_with('4') {
                    return Err(MeshError::Unsupported {
                        path: path.display().to_string(),
                        what: format!("MSH version {} (only 4.1 is read; re-export with Gmsh's -format msh41)", f[0]),
                    });
                }
                binary = f[1] == "1";
                if f[2] != "8" {
                    return Err(c.err(format!("data size {} (only 8-byte size_t is read)", f[2])));
                }
                if binary {
                    let one: [u8; 4] = c.bytes(4, "the endianness marker")?.try_into().unwrap();
                    c.big_endian = u32::from_le_bytes(one) != 1;
                    c.line();
                }
                seen_format = true;
                let end = c.expect_line("$EndMeshFormat")?;
                if end.trim() != "$EndMeshFormat" {
                    return Err(c.err("expected $EndMeshFormat"));
                }
            }
            "Nodes" => {
                if !seen_format {
                    return Err(c.err("$Nodes before $MeshFormat"));
                }
                if binary {
                    read_nodes_binary(&mut c, &mut nodes, &mut tag_index)?;
                } else {
                    read_nodes_ascii(&mut c, &mut nodes, &mut tag_index)?;
                }
                let end = c.expect_line("$EndNodes")?;
                if end.trim() != "$EndNodes" {
                    return Err(c.err(format!("expected $EndNodes, found '{}'", end.trim())));
                }
            }
            "Entities" => {
                physical = if binary {
                    read_entities_binary(&mut c)?
                } else {
                    read_entities_ascii(&mut c)?
                };
                let end = c.expect_line("$EndEntities")?;
                if end.trim() != "$EndEntities" {
                    return Err(c.err(format!("expected $EndEntities, found '{}'", end.trim())));
                }
            }
            "Elements" => {
                if binary {
                    read_elements_binary(&mut c, &mut raw_tets)?;
                } else {
                    read_elements_ascii(&mut c, &mut raw_tets)?;
                }
                let end = c.expect_line("$EndElements")?;
                if end.trim() != "$EndElements" {
                    return Err(c.err(format!("expected $EndElements, found '{}'", end.trim())));
                }
            }
            other => c.skip_section(other)?,
        }
    }
    if !seen_format {
        return Err(parse_err(
            path,
            1,
            "no $MeshFormat section: not a Gmsh file",
        ));
    }
    raw_tets.sort_by_key(|r| r.tag);
    let mut tets = Vec::with_capacity(raw_tets.len());
    let mut regions = Vec::with_capacity(raw_tets.len());
    for RawTet {
        nodes: t,
        line,
        entity,
        ..
    } in raw_tets
    {
        regions.push(physical.get(&entity).copied().unwrap_or(0));
        let mut out = [0u32; 4];
        for k in 0..4 {
            out[k] = *tag_index.get(&t[k]).ok_or_else(|| {
                parse_err(
                    path,
                    line,
                    format!(
                        "tetrahedron refers to node tag {} that $Nodes does not define",
                        t[k]
                    ),
                )
            })?;
        }
        tets.push(out);
    }
    let name = path.display().to_string();
    TetMesh::new(nodes, tets, &name)?.with_regions(regions, &name)
}

/// A tetrahedron as read: element tag, node tags, the line (or, in binary, the line
/// of its block) and its volume entity.
struct RawTet {
    tag: u64,
    nodes: [u64; 4],
    line: usize,
    entity: i32,
}

/// A physical tag as a region tag (positive, as Gmsh's volume groups are).
/// `line` is where the entity was read (in binary, the section's line).
fn region_of(c: &Cursor, line: usize, tag: i64) -> Result<u32, MeshError> {
    u32::try_from(tag)
        .ok()
        .filter(|&t| t > 0 && t <= i32::MAX as u32)
        .ok_or_else(|| {
            parse_err(
                c.path,
                line,
                format!("physical tag {tag} of a volume is not a positive 32-bit tag"),
            )
        })
}

/// `$Entities` in ASCII: the first physical tag of each volume entity.
fn read_entities_ascii(c: &mut Cursor) -> Result<HashMap<i32, u32>, MeshError> {
    let h = c.expect_line("the $Entities header")?;
    let h: Vec<u64> = nums(c, h, 4, "numPoints numCurves numSurfaces numVolumes")?;
    for _ in 0..h[0].saturating_add(h[1]).saturating_add(h[2]) {
        c.expect_line("a point, curve or surface entity")?;
    }
    let mut out = HashMap::new();
    for _ in 0..h[3] {
        let l = c.expect_line("a volume entity")?;
        let line = c.line_no() - 1;
        let tok: Vec<&str> = l.split_whitespace().collect();
        let bad = |what: &str| parse_err(c.path, line, format!("volume entity: {what}, in '{l}'"));
        if tok.len() < 8 || tok[1..7].iter().any(|t| t.parse::<f64>().is_err()) {
            return Err(bad(
                "expected volumeTag minX minY minZ maxX maxY maxZ numPhysicalTags",
            ));
        }
        let tag: i32 = tok[0]
            .parse()
            .map_err(|_| bad("the tag is not a 32-bit integer"))?;
        let n: usize = tok[7]
            .parse()
            .map_err(|_| bad("numPhysicalTags is not a count"))?;
        if tok.len() - 8 < n {
            return Err(bad(&format!(
                "it declares {n} physical tags, the line has fewer"
            )));
        }
        if n > 0 {
            let p: i64 = tok[8]
                .parse()
                .map_err(|_| bad("a physical tag is not an integer"))?;
            out.insert(tag, region_of(c, line, p)?);
        }
    }
    Ok(out)
}

/// `$Entities` in binary: the first physical tag of each volume entity.
fn read_entities_binary(c: &mut Cursor) -> Result<HashMap<i32, u32>, MeshError> {
    let counts = [
        c.u64("numPoints")?,
        c.u64("numCurves")?,
        c.u64("numSurfaces")?,
        c.u64("numVolumes")?,
    ];
    let mut out = HashMap::new();
    for (dim, &count) in counts.iter().enumerate() {
        // Each entity takes at least its tag, a point or box and a count.
        c.check_count(
            "$Entities declares an entity count of",
            count,
            4 + 24 + 8,
            |_, _, _| Ok(()),
        )?;
        for _ in 0..count {
            let tag = c.i32("entity tag")?;
            for _ in 0..if dim == 0 { 3 } else { 6 } {
                c.f64("entity bounds")?;
            }
            let n = c.u64("numPhysicalTags")?;
            c.check_count(
                "an entity declares a physical tag count of",
                n,
                4,
                |_, _, _| Ok(()),
            )?;
            let mut first = None;
            for _ in 0..n {
                let p = c.i32("physical tag")?;
                first.get_or_insert(p);
            }
            if dim > 0 {
                let b = c.u64("numBounding")?;
                c.check_count(
                    "an entity declares a bounding entity count of",
                    b,
                    4,
                    |_, _, _| Ok(()),
                )?;
                for _ in 0..b {
                    c.i32("bounding entity tag")?;
                }
            }
            if let (3, Some(p)) = (dim, first) {
                out.insert(tag, region_of(c, c.line_no(), p as i64)?);
            }
        }
    }
    c.line();
    Ok(out)
}

fn read_nodes_ascii(
    c: &mut Cursor,
    nodes: &mut Vec<Vec3>,
    tags: &mut HashMap<u64, u32>,
) -> Result<(), MeshError> {
    let h = c.expect_line("the $Nodes header")?;
    let h: Vec<u64> = nums(c, h, 4, "numEntityBlocks numNodes minNodeTag maxNodeTag")?;
    c.check_count(
        "$Nodes declares a node count of",
        h[1],
        MIN_ASCII_NODE_BYTES,
        check_nodes,
    )?;
    nodes.reserve(h[1] as usize);
    for _ in 0..h[0] {
        let b = c.expect_line("a node block header")?;
        let b: Vec<i64> = nums(c, b, 4, "entityDim entityTag parametric numNodesInBlock")?;
        let (parametric, count) = (b[2] != 0, b[3].max(0) as u64);
        c.check_count(
            "a node block declares a node count of",
            count,
            MIN_ASCII_NODE_BYTES,
            check_nodes,
        )?;
        check_nodes(
            &c.here(),
            "the node blocks declare a node count of",
            nodes.len() as u64 + count,
        )?;
        let count = count as usize;
        let mut block_tags = Vec::with_capacity(count);
        for _ in 0..count {
            let t = c.expect_line("a node tag")?;
            block_tags.push(nums::<u64>(c, t, 1, "node tag")?[0]);
        }
        for tag in block_tags {
            let l = c.expect_line("node coordinates")?;
            let v: Vec<f64> = nums(c, l, if parametric { 4 } else { 3 }, "x y z")?;
            if tags.insert(tag, nodes.len() as u32).is_some() {
                return Err(c.err(format!("node tag {tag} is defined twice")));
            }
            nodes.push(Vec3::new(v[0], v[1], v[2]));
        }
    }
    Ok(())
}

fn read_nodes_binary(
    c: &mut Cursor,
    nodes: &mut Vec<Vec3>,
    tags: &mut HashMap<u64, u32>,
) -> Result<(), MeshError> {
    let blocks = c.u64("numEntityBlocks")?;
    let total = c.u64("numNodes")?;
    c.u64("minNodeTag")?;
    c.u64("maxNodeTag")?;
    // A binary node is its tag and three coordinates, 8 bytes each.
    c.check_count("$Nodes declares a node count of", total, 32, check_nodes)?;
    nodes.reserve(total as usize);
    for _ in 0..blocks {
        let dim = c.i32("entityDim")?;
        c.i32("entityTag")?;
        let parametric = c.i32("parametric")? != 0;
        let count = c.u64("numNodesInBlock")?;
        c.check_count(
            "a node block declares a node count of",
            count,
            32,
            check_nodes,
        )?;
        check_nodes(
            &c.here(),
            "the node blocks declare a node count of",
            nodes.len() as u64 + count,
        )?;
        let count = count as usize;
        let mut block_tags = Vec::with_capacity(count);
        for _ in 0..count {
            block_tags.push(c.u64("node tag")?);
        }
        let extra = if parametric { dim.max(0) as usize } else { 0 };
        for tag in block_tags {
            let p = Vec3::new(c.f64("x")?, c.f64("y")?, c.f64("z")?);
            for _ in 0..extra {
                c.f64("parametric coordinate")?;
            }
            if tags.insert(tag, nodes.len() as u32).is_some() {
                return Err(c.err(format!("node tag {tag} is defined twice")));
            }
            nodes.push(p);
        }
    }
    c.line();
    Ok(())
}

/// Number of nodes of the Gmsh element types that may appear beside tetrahedra.
fn nodes_per_element(ty: i32) -> Option<usize> {
    Some(match ty {
        1 => 2,   // line
        2 => 3,   // triangle
        3 => 4,   // quadrangle
        4 => 4,   // tetrahedron
        5 => 8,   // hexahedron
        6 => 6,   // prism
        7 => 5,   // pyramid
        8 => 3,   // second-order line
        9 => 6,   // second-order triangle
        11 => 10, // second-order tetrahedron
        15 => 1,  // point
        _ => return None,
    })
}

fn read_elements_ascii(c: &mut Cursor, tets: &mut Vec<RawTet>) -> Result<(), MeshError> {
    let h = c.expect_line("the $Elements header")?;
    let h: Vec<u64> = nums(
        c,
        h,
        4,
        "numEntityBlocks numElements minElementTag maxElementTag",
    )?;
    for _ in 0..h[0] {
        let b = c.expect_line("an element block header")?;
        let b: Vec<i64> = nums(
            c,
            b,
            4,
            "entityDim entityTag elementType numElementsInBlock",
        )?;
        let (ty, count) = (b[2] as i32, b[3].max(0) as usize);
        let entity = if b[0] == 3 { b[1] as i32 } else { 0 };
        for _ in 0..count {
            let l = c.expect_line("an element")?;
            if ty == 4 {
                let v: Vec<u64> = nums(c, l, 5, "tag n1 n2 n3 n4")?;
                tets.push(RawTet {
                    tag: v[0],
                    nodes: [v[1], v[2], v[3], v[4]],
                    line: c.line_no() - 1,
                    entity,
                });
            }
        }
    }
    Ok(())
}

fn read_elements_binary(c: &mut Cursor, tets: &mut Vec<RawTet>) -> Result<(), MeshError> {
    let blocks = c.u64("numEntityBlocks")?;
    c.u64("numElements")?;
    c.u64("minElementTag")?;
    c.u64("maxElementTag")?;
    for _ in 0..blocks {
        let dim = c.i32("entityDim")?;
        let entity = c.i32("entityTag")?;
        let entity = if dim == 3 { entity } else { 0 };
        let ty = c.i32("elementType")?;
        let count = c.u64("numElementsInBlock")? as usize;
        let k = nodes_per_element(ty)
            .ok_or_else(|| c.err(format!("element type {ty} in binary data is not supported")))?;
        c.check_count(
            "an element block declares an element count of",
            count as u64,
            (k as u64 + 1) * 8,
            check_tets,
        )?;
        let line = c.line_no();
        for _ in 0..count {
            let tag = c.u64("element tag")?;
            let mut t = [0u64; 4];
            for slot in t.iter_mut().take(k) {
                *slot = c.u64("element node")?;
            }
            for _ in 4..k.max(4) {
                c.u64("element node")?;
            }
            if ty == 4 {
                tets.push(RawTet {
                    tag,
                    nodes: t,
                    line,
                    entity,
                });
            }
        }
    }
    c.line();
    Ok(())
}

/// One volume entity of the written file: its tag, its region (0: none), the
/// tetrahedra it holds (indices into the mesh) and their bounding box.
struct Entity {
    tag: i32,
    region: u32,
    tets: Vec<usize>,
    bounds: [f64; 6],
}

/// The volume entities [`write`] writes: one per region, in ascending tag order
/// (entity tag = region tag; an untagged part gets the smallest tag no region uses).
fn entities(mesh: &TetMesh) -> Vec<Entity> {
    let counts = mesh.region_counts();
    // The untagged part's entity: the smallest tag no region uses.
    let spare = (1..=i32::MAX)
        .find(|t| counts.binary_search_by_key(&(*t as u32), |c| c.0).is_err())
        .unwrap_or(1);
    let mut out: Vec<Entity> = counts
        .iter()
        .map(|&(r, n)| Entity {
            tag: if r == 0 { spare } else { r as i32 },
            region: r,
            tets: Vec::with_capacity(n),
            bounds: [
                f64::INFINITY,
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
        })
        .collect();
    for (i, (t, r)) in mesh.tets.iter().zip(&mesh.regions).enumerate() {
        let e = &mut out[counts.binary_search_by_key(r, |c| c.0).unwrap_or(0)];
        e.tets.push(i);
        for &v in t {
            let p = mesh.nodes[v as usize];
            for k in 0..3 {
                e.bounds[k] = e.bounds[k].min(p[k]);
                e.bounds[k + 3] = e.bounds[k + 3].max(p[k]);
            }
        }
    }
    out
}

/// Writes a Gmsh 4.1 file, ASCII or binary: one volume entity per region, with a
/// physical group per tagged region (node tags are 1-based; element tags are the
/// tetrahedra's 1-based indices, so the file reads back in the mesh's order).
pub fn write(mesh: &TetMesh, path: &Path, binary: bool) -> Result<(), MeshError> {
    let f = std::fs::File::create(path).map_err(|e| io_err(path, e))?;
    let mut w = std::io::BufWriter::new(f);
    let n = mesh.nodes.len() as u64;
    let m = mesh.tets.len() as u64;
    let ents = entities(mesh);
    let tagged = mesh.has_regions();
    let groups: Vec<&Entity> = ents.iter().filter(|e| e.region > 0).collect();
    let first = ents[0].tag;
    let r: std::io::Result<()> = (|| {
        if binary {
            w.write_all(b"$MeshFormat\n4.1 1 8\n")?;
            w.write_all(&1i32.to_le_bytes())?;
            w.write_all(b"\n$EndMeshFormat\n")?;
        } else {
            writeln!(w, "$MeshFormat\n4.1 0 8\n$EndMeshFormat")?;
        }
        if tagged {
            // $PhysicalNames is ASCII in both forms of the format.
            writeln!(w, "$PhysicalNames\n{}", groups.len())?;
            for e in &groups {
                writeln!(w, "3 {} \"region_{}\"", e.region, e.region)?;
            }
            writeln!(w, "$EndPhysicalNames\n$Entities")?;
            if binary {
                for v in [0u64, 0, 0, ents.len() as u64] {
                    w.write_all(&v.to_le_bytes())?;
                }
                for e in &ents {
                    w.write_all(&e.tag.to_le_bytes())?;
                    for b in e.bounds {
                        w.write_all(&b.to_le_bytes())?;
                    }
                    let np = (e.region > 0) as u64;
                    w.write_all(&np.to_le_bytes())?;
                    if np > 0 {
                        w.write_all(&(e.region as i32).to_le_bytes())?;
                    }
                    w.write_all(&0u64.to_le_bytes())?;
                }
                w.write_all(b"\n")?;
            } else {
                writeln!(w, "0 0 0 {}", ents.len())?;
                for e in &ents {
                    let b = e.bounds;
                    write!(
                        w,
                        "{} {:?} {:?} {:?} {:?} {:?} {:?}",
                        e.tag, b[0], b[1], b[2], b[3], b[4], b[5]
                    )?;
                    if e.region > 0 {
                        writeln!(w, " 1 {} 0", e.region)?;
                    } else {
                        writeln!(w, " 0 0")?;
                    }
                }
            }
            writeln!(w, "$EndEntities")?;
        }
        if binary {
            w.write_all(b"$Nodes\n")?;
            for v in [1, n, 1, n] {
                w.write_all(&v.to_le_bytes())?;
            }
            for v in [3i32, first, 0] {
                w.write_all(&v.to_le_bytes())?;
            }
            w.write_all(&n.to_le_bytes())?;
            for i in 1..=n {
                w.write_all(&i.to_le_bytes())?;
            }
            for p in &mesh.nodes {
                for k in 0..3 {
                    w.write_all(&p[k].to_le_bytes())?;
                }
            }
            w.write_all(b"\n$EndNodes\n$Elements\n")?;
            for v in [ents.len() as u64, m, 1, m] {
                w.write_all(&v.to_le_bytes())?;
            }
            for e in &ents {
                for v in [3i32, e.tag, 4] {
                    w.write_all(&v.to_le_bytes())?;
                }
                w.write_all(&(e.tets.len() as u64).to_le_bytes())?;
                for &i in &e.tets {
                    w.write_all(&(i as u64 + 1).to_le_bytes())?;
                    for &v in &mesh.tets[i] {
                        w.write_all(&(v as u64 + 1).to_le_bytes())?;
                    }
                }
            }
            w.write_all(b"\n$EndElements\n")?;
        } else {
            writeln!(w, "$Nodes\n1 {n} 1 {n}\n3 {first} 0 {n}")?;
            for i in 1..=n {
                writeln!(w, "{i}")?;
            }
            for p in &mesh.nodes {
                // `{:?}` prints the shortest string that reads back to the same f64.
                writeln!(w, "{:?} {:?} {:?}", p.x, p.y, p.z)?;
            }
            writeln!(w, "$EndNodes\n$Elements\n{} {m} 1 {m}", ents.len())?;
            for e in &ents {
                writeln!(w, "3 {} 4 {}", e.tag, e.tets.len())?;
                for &i in &e.tets {
                    let t = mesh.tets[i];
                    writeln!(
                        w,
                        "{} {} {} {} {}",
                        i + 1,
                        t[0] + 1,
                        t[1] + 1,
                        t[2] + 1,
                        t[3] + 1
                    )?;
                }
            }
            writeln!(w, "$EndElements")?;
        }
        w.flush()
    })();
    r.map_err(|e| io_err(path, e))
}
