#!/usr/bin/env python3
"""Writes the small generated seeds of the fuzz targets that have no real file of
the project to start from (images, tool meshes, CDR samples, VTK variants). The
mesh seeds that Palpate writes itself come from `palpate mesh generate box` (see
fuzz/run). Run from fuzz/: python3 seeds/make_seeds.py"""
import base64, gzip, struct, zlib, os

def put(target, name, data):
    os.makedirs(f"seeds/{target}", exist_ok=True)
    with open(f"seeds/{target}/{name}", "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())

N = 4  # a 4 x 4 x 4 label map: a 2 x 2 x 2 block of label 1 in label 0
labels = bytes(1 if 1 <= i <= 2 and 1 <= j <= 2 and 1 <= k <= 2 else 0
               for k in range(N) for j in range(N) for i in range(N))

# NIfTI-1 (first byte: even .nii, odd .nii.gz)
def nifti(sform):
    h = bytearray(352)
    struct.pack_into("<i", h, 0, 348)
    struct.pack_into("<8h", h, 40, 3, N, N, N, 1, 1, 1, 1)
    struct.pack_into("<hh", h, 70, 2, 8)  # uint8
    struct.pack_into("<8f", h, 76, 1, 1, 1, 1.5, 0, 0, 0, 0)
    struct.pack_into("<ff", h, 108, 352, 1)
    h[123] = 2  # millimetres
    if sform:
        struct.pack_into("<h", h, 254, 1)
        struct.pack_into("<12f", h, 280, 1, 0, 0, 5, 0, 1, 0, -5, 0, 0, 1.5, 0)
    else:
        struct.pack_into("<h", h, 252, 1)
        struct.pack_into("<6f", h, 256, 0, 0, 0.7071068, 1, 2, 3)
    h[344:348] = b"n+1\0"
    return bytes(h) + labels
put("nifti", "sform.nii", b"\x00" + nifti(True))
put("nifti", "qform.nii", b"\x00" + nifti(False))
put("nifti", "sform.nii.gz", b"\x01" + gzip.compress(nifti(True), 1, mtime=0))

# NRRD (first byte: even attached, odd detached: the header, NUL, the data file fuzz.raw)
hdr = f"NRRD0004\ntype: uint8\ndimension: 3\nsizes: {N} {N} {N}\n"
put("nrrd", "raw.nrrd", "\0" + hdr + "space directions: (1,0,0) (0,1,0) (0,0,1.5)\nspace origin: (5,-5,0)\nencoding: raw\n\n" + labels.decode("latin1"))
put("nrrd", "gzip.nrrd", ("\0" + hdr + "spacings: 1 1 1\nendian: little\nencoding: gzip\n\n").encode() + gzip.compress(labels, 1, mtime=0))
put("nrrd", "ascii.nrrd", "\0" + hdr + "space units: \"mm\" \"mm\" \"mm\"\nencoding: ascii\n\n" + " ".join(str(b) for b in labels) + "\n")
put("nrrd", "detached.nhdr", ("\1" + hdr.replace("uint8", "short") + "endian: big\nencoding: raw\ndata file: fuzz.raw\n\n").encode() + b"\0"
    + b"".join(struct.pack(">h", b) for b in labels))

# VTI: ASCII, base64 and zlib-compressed appended data
def vti(array):
    return (f'<?xml version="1.0"?>\n<VTKFile type="ImageData" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n'
            f'<ImageData WholeExtent="0 {N-1} 0 {N-1} 0 {N-1}" Origin="5 -5 0" Spacing="1 1 1.5" Direction="1 0 0 0 1 0 0 0 1">\n'
            f'<Piece Extent="0 {N-1} 0 {N-1} 0 {N-1}"><PointData Scalars="labels">{array}</PointData></Piece>\n</ImageData>\n')
put("vti", "ascii.vti", vti('<DataArray type="UInt8" Name="labels" format="ascii">' + " ".join(map(str, labels)) + "</DataArray>") + "</VTKFile>\n")
put("vti", "base64.vti", vti('<DataArray type="UInt8" Name="labels" format="binary">'
    + base64.b64encode(struct.pack("<Q", len(labels)) + labels).decode() + "</DataArray>") + "</VTKFile>\n")
z = zlib.compress(labels)
put("vti", "zlib.vti", (vti('<DataArray type="UInt8" Name="labels" format="appended" offset="0"/>')
    .replace('header_type="UInt64"', 'header_type="UInt64" compressor="vtkZLibDataCompressor"')
    + '<AppendedData encoding="base64">_').encode() + base64.b64encode(struct.pack("<QQQQ", 1, len(labels), len(labels), len(z)))
    + base64.b64encode(z) + b"\n</AppendedData>\n</VTKFile>\n")

# VTU: ASCII and base64 appended (the base64 one is Palpate's own, from fuzz/run)
pts = [0,0,0, 1,0,0, 0,1,0, 0,0,1]
put("vtu", "ascii.vtu", '<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian">\n'
    '<UnstructuredGrid><Piece NumberOfPoints="4" NumberOfCells="1">\n'
    '<Points><DataArray type="Float32" NumberOfComponents="3" format="ascii">' + " ".join(map(str, pts)) + '</DataArray></Points>\n'
    '<Cells><DataArray type="Int32" Name="connectivity" format="ascii">0 1 2 3</DataArray>\n'
    '<DataArray type="Int32" Name="offsets" format="ascii">4</DataArray>\n'
    '<DataArray type="UInt8" Name="types" format="ascii">10</DataArray></Cells>\n'
    '</Piece></UnstructuredGrid>\n</VTKFile>\n')
blocks = [struct.pack("<12f", *pts), struct.pack("<4i", 0, 1, 2, 3), struct.pack("<i", 4), bytes([10])]
offs, app = [], b""
for b in blocks:
    offs.append(len(app)); app += base64.b64encode(struct.pack("<I", len(b)) + b)
put("vtu", "appended.vtu", ('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt32">\n'
    '<UnstructuredGrid><Piece NumberOfPoints="4" NumberOfCells="1">\n'
    f'<Points><DataArray type="Float32" NumberOfComponents="3" format="appended" offset="{offs[0]}"/></Points>\n'
    f'<Cells><DataArray type="Int32" Name="connectivity" format="appended" offset="{offs[1]}"/>\n'
    f'<DataArray type="Int32" Name="offsets" format="appended" offset="{offs[2]}"/>\n'
    f'<DataArray type="UInt8" Name="types" format="appended" offset="{offs[3]}"/></Cells>\n'
    '</Piece></UnstructuredGrid>\n<AppendedData encoding="base64">_').encode() + app + b"\n</AppendedData>\n</VTKFile>\n")

# VTK legacy binary (big-endian, as the format says)
put("vtk", "binary.vtk", b"# vtk DataFile Version 3.0\npalpate\nBINARY\nDATASET UNSTRUCTURED_GRID\nPOINTS 4 float\n"
    + struct.pack(">12f", *pts) + b"\nCELLS 1 5\n" + struct.pack(">5i", 4, 0, 1, 2, 3)
    + b"\nCELL_TYPES 1\n" + struct.pack(">i", 10) + b"\n")

# Tool meshes (first byte: even STL, odd OBJ): a tetrahedron, closed and outward
tris = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
v = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
put("tool_mesh", "tet.obj", "\x01# a tetrahedron\n" + "".join(f"v {a} {b} {c}\n" for a, b, c in v)
    + "".join(f"f {a+1} {b+1}/1 {c+1}//1\n" for a, b, c in tris) + "f -4 -3 -2 -1\n")
put("tool_mesh", "tet_binary.stl", b"\x00" + b"palpate".ljust(80, b" ") + struct.pack("<I", 4)
    + b"".join(struct.pack("<12fH", 0, 0, 0, *v[a], *v[b], *v[c], 0) for a, b, c in tris))
put("tool_mesh", "tet_ascii.stl", "\x00solid tet\n" + "".join(
    "facet normal 0 0 0\nouter loop\n" + "".join(f"vertex {x} {y} {z}\n" for x, y, z in (v[a], v[b], v[c]))
    + "endloop\nendfacet\n" for a, b, c in tris) + "endsolid tet\n")

# CDR samples (first byte picks the reader: 0 pose; 1-3 reset, 4-6 pause under the
# enhanced, cyclone and basic mappings), each with its encapsulation header
def pose(le=True):
    e = "<" if le else ">"
    body = struct.pack(e + "iI", 12, 500) + struct.pack(e + "I", 6) + b"world\0"
    body += b"\0" * (-len(body) % 8)
    body += struct.pack(e + "7d", 0.01, 0.0, 0.03, 0.0, 0.0, 0.0, 1.0)
    return (b"\x00\x01\x00\x00" if le else b"\x00\x00\x00\x00") + body
put("cdr", "pose_le", b"\x00" + pose(True))
put("cdr", "pose_be", b"\x07" + pose(False))
cyc = bytes(range(8)) + struct.pack("<iI", 0, 1)
basic = bytes(range(16)) + struct.pack("<iI", 0, 1) + struct.pack("<I", 1) + b"\0"
for k, (name, hdr) in enumerate([("enhanced", b""), ("cyclone", cyc), ("basic", basic)]):
    put("cdr", f"reset_{name}", bytes([1 + k]) + b"\x00\x01\x00\x00" + hdr + b"\x00")
    put("cdr", f"pause_{name}", bytes([4 + k]) + b"\x00\x01\x00\x00" + hdr + b"\x01")

# VTU with zlib-compressed appended base64 data (header and blocks encoded apart)
def zblock(raw):
    z = zlib.compress(raw)
    return base64.b64encode(struct.pack("<QQQQ", 1, len(raw), len(raw), len(z))) + base64.b64encode(z)
offs, app = [], b""
for b in [struct.pack("<12d", *pts), struct.pack("<4q", 0, 1, 2, 3), struct.pack("<q", 4), bytes([10])]:
    offs.append(len(app)); app += zblock(b)
put("vtu", "zlib.vtu", ('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64" compressor="vtkZLibDataCompressor">\n'
    '<UnstructuredGrid><Piece NumberOfPoints="4" NumberOfCells="1">\n'
    f'<Points><DataArray type="Float64" NumberOfComponents="3" format="appended" offset="{offs[0]}"/></Points>\n'
    f'<Cells><DataArray type="Int64" Name="connectivity" format="appended" offset="{offs[1]}"/>\n'
    f'<DataArray type="Int64" Name="offsets" format="appended" offset="{offs[2]}"/>\n'
    f'<DataArray type="UInt8" Name="types" format="appended" offset="{offs[3]}"/></Cells>\n'
    '</Piece></UnstructuredGrid>\n<AppendedData encoding="base64">_').encode() + app + b"\n</AppendedData>\n</VTKFile>\n")
