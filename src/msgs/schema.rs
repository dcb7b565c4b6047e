//! Message definitions in rosbag2's `ros2msg` text form, and CDR bytes as they travel.
//!
//! A recording names each channel's type `pkg/msg/Type` and stores, as its schema, the
//! concatenated definition that `ros2 bag record` writes: the type's own `.msg` text,
//! then for every type it depends on (depth first, each once) a line of exactly 80
//! `=`, a line `MSG: pkg/Type` (no `/msg/`) and that type's `.msg` text. The Python
//! `mcap-ros2-support` decoder, `rosbags` and Foxglove all parse this form.
//!
//! The standard definitions below are the field lines of the ROS 2 (Jazzy) `.msg`
//! files; Palpate's own are the files of `msg/msg/`, compiled in.

use serde::{de::DeserializeOwned, Serialize};

/// The `.msg` text of a type named `pkg/Type` (or `pkg/msg/Type`), if known.
pub fn msg_text(name: &str) -> Option<&'static str> {
    let name = name.replacen("/msg/", "/", 1);
    Some(match name.as_str() {
        "builtin_interfaces/Time" => "int32 sec\nuint32 nanosec\n",
        "builtin_interfaces/Duration" => "int32 sec\nuint32 nanosec\n",
        "std_msgs/Header" => "builtin_interfaces/Time stamp\nstring frame_id\n",
        "geometry_msgs/Point" => "float64 x\nfloat64 y\nfloat64 z\n",
        "geometry_msgs/Quaternion" => "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
        "geometry_msgs/Pose" => "Point position\nQuaternion orientation\n",
        "geometry_msgs/PoseStamped" => "std_msgs/Header header\nPose pose\n",
        "geometry_msgs/Vector3" => "float64 x\nfloat64 y\nfloat64 z\n",
        "geometry_msgs/Wrench" => "Vector3 force\nVector3 torque\n",
        "geometry_msgs/WrenchStamped" => "std_msgs/Header header\nWrench wrench\n",
        "rosgraph_msgs/Clock" => "builtin_interfaces/Time clock\n",
        "std_msgs/ColorRGBA" => "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
        "sensor_msgs/CompressedImage" => "std_msgs/Header header\nstring format\nuint8[] data\n",
        "visualization_msgs/UVCoordinate" => "float32 u\nfloat32 v\n",
        "visualization_msgs/MeshFile" => "string filename\nuint8[] data\n",
        "visualization_msgs/Marker" => MARKER_MSG,
        "visualization_msgs/MarkerArray" => "Marker[] markers\n",
        "geometry_msgs/Transform" => "Vector3 translation\nQuaternion rotation\n",
        "geometry_msgs/TransformStamped" => {
            "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
        }
        "tf2_msgs/TFMessage" => "geometry_msgs/TransformStamped[] transforms\n",
        "diagnostic_msgs/KeyValue" => "string key\nstring value\n",
        "diagnostic_msgs/DiagnosticStatus" => {
            "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\n\nbyte level\nstring name\nstring message\nstring hardware_id\nKeyValue[] values\n"
        }
        "diagnostic_msgs/DiagnosticArray" => "std_msgs/Header header\nDiagnosticStatus[] status\n",
        "palpate_msgs/DeformedMesh" => include_str!("../../msg/msg/DeformedMesh.msg"),
        "palpate_msgs/MeshTopology" => include_str!("../../msg/msg/MeshTopology.msg"),
        "palpate_msgs/ToolContact" => include_str!("../../msg/msg/ToolContact.msg"),
        "palpate_msgs/ContactState" => include_str!("../../msg/msg/ContactState.msg"),
        "palpate_msgs/LoopEvent" => include_str!("../../msg/msg/LoopEvent.msg"),
        "palpate_msgs/ToolCoupling" => include_str!("../../msg/msg/ToolCoupling.msg"),
        "palpate_msgs/CouplingState" => include_str!("../../msg/msg/CouplingState.msg"),
        "palpate_msgs/HapticAnswer" => include_str!("../../msg/msg/HapticAnswer.msg"),
        _ => return None,
    })
}

/// The field and constant lines of Jazzy's `visualization_msgs/msg/Marker.msg`.
const MARKER_MSG: &str = "int32 ARROW=0
int32 CUBE=1
int32 SPHERE=2
int32 CYLINDER=3
int32 LINE_STRIP=4
int32 LINE_LIST=5
int32 CUBE_LIST=6
int32 SPHERE_LIST=7
int32 POINTS=8
int32 TEXT_VIEW_FACING=9
int32 MESH_RESOURCE=10
int32 TRIANGLE_LIST=11
int32 ARROW_STRIP=12

int32 ADD=0
int32 MODIFY=0
int32 DELETE=2
int32 DELETEALL=3

std_msgs/Header header
string ns
int32 id
int32 type
int32 action
geometry_msgs/Pose pose
geometry_msgs/Vector3 scale
std_msgs/ColorRGBA color
builtin_interfaces/Duration lifetime
bool frame_locked
geometry_msgs/Point[] points
std_msgs/ColorRGBA[] colors
string texture_resource
sensor_msgs/CompressedImage texture
UVCoordinate[] uv_coordinates
string text
string mesh_resource
MeshFile mesh_file
bool mesh_use_embedded_materials
";

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
    "uint64", "float32", "float64", "string", "wstring",
];

/// The types a definition refers to, fully qualified (`pkg/Type`), in order of first use.
fn dependencies(pkg: &str, text: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        let Some(ty) = line.split_whitespace().next() else {
            continue;
        };
        if line
            .split_whitespace()
            .nth(1)
            .is_some_and(|n| n.contains('='))
        {
            continue; // a constant
        }
        let base = ty.split('[').next().unwrap_or(ty);
        let base = base.split("<=").next().unwrap_or(base);
        if PRIMITIVES.contains(&base) {
            continue;
        }
        let full = if base.contains('/') {
            base.replacen("/msg/", "/", 1)
        } else if base == "Header" {
            "std_msgs/Header".to_string()
        } else {
            format!("{pkg}/{base}")
        };
        if !out.contains(&full) {
            out.push(full);
        }
    }
    out
}

/// Error of [`definition`]: a type (or one it uses) has no known definition.
#[derive(Debug, thiserror::Error)]
#[error("no message definition for '{0}'")]
pub struct UnknownType(pub String);

/// The schema text of `name` (`pkg/msg/Type`) as rosbag2 writes it.
pub fn definition(name: &str) -> Result<String, UnknownType> {
    let top = name.replacen("/msg/", "/", 1);
    let text = msg_text(&top).ok_or_else(|| UnknownType(name.to_string()))?;
    let mut out = text.to_string();
    let mut seen = vec![top.clone()];
    let mut order: Vec<String> = Vec::new();
    fn visit(
        name: &str,
        seen: &mut Vec<String>,
        order: &mut Vec<String>,
    ) -> Result<(), UnknownType> {
        let text = msg_text(name).ok_or_else(|| UnknownType(name.to_string()))?;
        let pkg = name.split('/').next().unwrap_or("");
        for d in dependencies(pkg, text) {
            if seen.contains(&d) {
                continue;
            }
            seen.push(d.clone());
            order.push(d.clone());
            visit(&d, seen, order)?;
        }
        Ok(())
    }
    visit(&top, &mut seen, &mut order)?;
    for d in order {
        if !out.ends_with('\n') {
            out.push('\n');
        }
        out.push_str(&"=".repeat(80));
        out.push_str("\nMSG: ");
        out.push_str(&d);
        out.push('\n');
        out.push_str(msg_text(&d).unwrap_or(""));
    }
    Ok(out)
}

/// Serialises a message as it travels over DDS and sits in a recording: the 4-byte
/// encapsulation header of little-endian CDR, then the CDR body.
pub fn to_cdr<T: Serialize>(msg: &T) -> Vec<u8> {
    let mut out = vec![0u8, 1, 0, 0];
    // Serialising a plain struct into a Vec cannot fail.
    cdr_encoding::to_writer::<T, byteorder::LittleEndian, _>(&mut out, msg)
        .expect("CDR serialisation of a message struct");
    out
}

/// Error of [`from_cdr`].
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// Shorter than the encapsulation header.
    #[error("{0} bytes: too short for a CDR message")]
    Short(usize),
    /// An encapsulation other than CDR.
    #[error("encapsulation {0:#06x} is not CDR (0x0000 big-endian, 0x0001 little-endian)")]
    Encapsulation(u16),
    /// The body did not decode as the type.
    #[error("CDR body: {0}")]
    Body(String),
}

/// Decodes a CDR message with its encapsulation header.
pub fn from_cdr<T: DeserializeOwned>(data: &[u8]) -> Result<T, CdrError> {
    if data.len() < 4 {
        return Err(CdrError::Short(data.len()));
    }
    let kind = u16::from_be_bytes([data[0], data[1]]);
    let body = &data[4..];
    let r = match kind {
        0x0001 => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        0x0000 => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        k => return Err(CdrError::Encapsulation(k)),
    };
    r.map(|(v, _)| v).map_err(|e| CdrError::Body(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{PoseStamped, WrenchStamped};

    #[test]
    fn pose_stamped_as_rosbag2_writes_it() {
        let d = definition("geometry_msgs/msg/PoseStamped").unwrap();
        let sep = "=".repeat(80);
        let expect = format!(
            "std_msgs/Header header\nPose pose\n{sep}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n{sep}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n{sep}\nMSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n{sep}\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n{sep}\nMSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
        );
        assert_eq!(d, expect);
        assert!(!d.contains('\r'));
    }

    #[test]
    fn every_recorded_type_resolves() {
        for t in [
            "geometry_msgs/msg/WrenchStamped",
            "rosgraph_msgs/msg/Clock",
            "diagnostic_msgs/msg/DiagnosticArray",
            "palpate_msgs/msg/DeformedMesh",
            "palpate_msgs/msg/MeshTopology",
            "palpate_msgs/msg/ContactState",
            "palpate_msgs/msg/LoopEvent",
            "palpate_msgs/msg/CouplingState",
            "palpate_msgs/msg/HapticAnswer",
            "visualization_msgs/msg/Marker",
            "visualization_msgs/msg/MarkerArray",
            "tf2_msgs/msg/TFMessage",
        ] {
            let d = definition(t).unwrap();
            assert!(d.contains("MSG: builtin_interfaces/Time"), "{t}");
        }
        assert!(definition("palpate_msgs/msg/ContactState")
            .unwrap()
            .contains("MSG: palpate_msgs/ToolContact\n"));
        assert!(definition("palpate_msgs/msg/CouplingState")
            .unwrap()
            .contains("MSG: palpate_msgs/ToolCoupling\n"));
        let tf = definition("tf2_msgs/msg/TFMessage").unwrap();
        for d in [
            "MSG: geometry_msgs/TransformStamped\n",
            "MSG: geometry_msgs/Transform\n",
            "MSG: geometry_msgs/Quaternion\n",
        ] {
            assert!(tf.contains(d), "{d}");
        }
        let m = definition("visualization_msgs/msg/MarkerArray").unwrap();
        for d in [
            "MSG: visualization_msgs/Marker\n",
            "MSG: std_msgs/ColorRGBA\n",
            "MSG: sensor_msgs/CompressedImage\n",
            "MSG: visualization_msgs/UVCoordinate\n",
            "MSG: visualization_msgs/MeshFile\n",
            "MSG: builtin_interfaces/Duration\n",
        ] {
            assert!(m.contains(d), "{d}");
        }
        assert!(definition("nope/msg/Nothing").is_err());
    }

    #[test]
    fn cdr_round_trip_and_header() {
        let mut w = WrenchStamped::default();
        w.header.frame_id = "probe".into();
        w.wrench.force.z = -0.25;
        let b = to_cdr(&w);
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        let back: WrenchStamped = from_cdr(&b).unwrap();
        assert_eq!(back, w);
        assert!(from_cdr::<PoseStamped>(&b[..3]).is_err());
        assert!(from_cdr::<PoseStamped>(&[0, 9, 0, 0, 1]).is_err());
    }
}
