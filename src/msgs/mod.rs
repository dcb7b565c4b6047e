//! ROS 2 message types as plain serde structs, each mirroring its `.msg` definition
//! field for field (CDR is positional, so the order of the fields is the wire format).
//! The standard ones mirror `builtin_interfaces`, `std_msgs` and `geometry_msgs`;
//! Palpate's own mirror `msg/msg/*.msg` (checked field for field by `tests/msgs.rs`).
//!
//! Plain data, below everything that sends or stores a message: the session's
//! outputs ([`crate::session`]), the recordings ([`crate::record`]), the live view
//! ([`crate::live`]) and the ROS 2 node ([`crate::ros`]) all use these structs, and
//! [`schema`] gives their `.msg` definitions and CDR bytes. Nothing here talks DDS.

pub mod schema;

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nanosec: u32,
}

impl Time {
    /// From seconds.
    pub fn from_secs(t: f64) -> Time {
        let sec = t.floor();
        Time {
            sec: sec as i32,
            nanosec: ((t - sec) * 1e9).round().min(999_999_999.0) as u32,
        }
    }
    /// To seconds.
    pub fn secs(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Stamp.
    pub stamp: Time,
    /// Frame.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Header.
    pub header: Header,
    /// Pose.
    pub pose: Pose,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl From<[f64; 3]> for Vector3 {
    fn from(v: [f64; 3]) -> Self {
        Vector3 {
            x: v[0],
            y: v[1],
            z: v[2],
        }
    }
}

/// `geometry_msgs/msg/Wrench`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    /// Force (N).
    pub force: Vector3,
    /// Torque (N m).
    pub torque: Vector3,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped {
    /// Header: the stamp of the pose this wrench answers.
    pub header: Header,
    /// Wrench of the tissue on the tool.
    pub wrench: Wrench,
}

/// `std_msgs/msg/ColorRGBA`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRGBA {
    /// Red.
    pub r: f32,
    /// Green.
    pub g: f32,
    /// Blue.
    pub b: f32,
    /// Alpha.
    pub a: f32,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RosDuration {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nanosec: u32,
}

/// `sensor_msgs/msg/CompressedImage` (only as a member of Marker).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Header.
    pub header: Header,
    /// Format.
    pub format: String,
    /// Data.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/UVCoordinate`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UvCoordinate {
    /// u.
    pub u: f32,
    /// v.
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshFile {
    /// File name.
    pub filename: String,
    /// Contents.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker` as of ROS 2 Jazzy.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    /// Header.
    pub header: Header,
    /// Namespace.
    pub ns: String,
    /// Id.
    pub id: i32,
    /// Type (11 = TRIANGLE_LIST).
    #[serde(rename = "type")]
    pub type_: i32,
    /// Action (0 = ADD).
    pub action: i32,
    /// Pose.
    pub pose: Pose,
    /// Scale.
    pub scale: Vector3,
    /// Colour.
    pub color: ColorRGBA,
    /// Lifetime.
    pub lifetime: RosDuration,
    /// Frame locked.
    pub frame_locked: bool,
    /// Points (three per triangle).
    pub points: Vec<Point>,
    /// Per-point colours.
    pub colors: Vec<ColorRGBA>,
    /// Texture resource.
    pub texture_resource: String,
    /// Texture.
    pub texture: CompressedImage,
    /// UV coordinates.
    pub uv_coordinates: Vec<UvCoordinate>,
    /// Text.
    pub text: String,
    /// Mesh resource.
    pub mesh_resource: String,
    /// Mesh file.
    pub mesh_file: MeshFile,
    /// Use embedded materials.
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    /// `type` ARROW.
    pub const ARROW: i32 = 0;
    /// `type` SPHERE_LIST.
    pub const SPHERE_LIST: i32 = 7;
    /// `type` TRIANGLE_LIST.
    pub const TRIANGLE_LIST: i32 = 11;
    /// `action` ADD (add or modify).
    pub const ADD: i32 = 0;
    /// `action` DELETE (the marker of this `ns` and `id`).
    pub const DELETE: i32 = 2;
}

/// `visualization_msgs/msg/MarkerArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    /// Markers.
    pub markers: Vec<Marker>,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Header: the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child frame's pose in the parent's.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage` (the type of `/tf`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// Transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// 0 OK, 1 WARN, 2 ERROR, 3 STALE.
    pub level: u8,
    /// Name.
    pub name: String,
    /// Message.
    pub message: String,
    /// Hardware id.
    pub hardware_id: String,
    /// Values.
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Header.
    pub header: Header,
    /// Statuses.
    pub status: Vec<DiagnosticStatus>,
}

/// `palpate_msgs/msg/DeformedMesh` (`msg/msg/DeformedMesh.msg`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DeformedMesh {
    /// Header.
    pub header: Header,
    /// Loop tick.
    pub tick: u64,
    /// Node positions, x y z per node (m).
    pub positions: Vec<f32>,
}

/// `palpate_msgs/msg/MeshTopology` (`msg/msg/MeshTopology.msg`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshTopology {
    /// Header.
    pub header: Header,
    /// Nodes.
    pub node_count: u32,
    /// Surface triangles, three indices each.
    pub surface_triangles: Vec<u32>,
    /// Tetrahedra, four indices each.
    pub tetrahedra: Vec<u32>,
    /// Rest positions, x y z per node (m).
    pub rest_positions: Vec<f32>,
}

/// `palpate_msgs/msg/ToolContact` (`msg/msg/ToolContact.msg`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ToolContact {
    /// Tool name.
    pub name: String,
    /// Whether the tool takes part in contact (false: retracted).
    pub active: bool,
    /// Contact points.
    pub contact_points: u32,
    /// Depth into the undeformed surface (m).
    pub depth: f64,
    /// Force of the tissue on the tool (N).
    pub force: Vector3,
    /// Torque (N m).
    pub torque: Vector3,
    /// Largest force so far (N).
    pub max_force: f64,
}

/// `palpate_msgs/msg/ContactState` (`msg/msg/ContactState.msg`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactState {
    /// Header.
    pub header: Header,
    /// Loop tick.
    pub tick: u64,
    /// Tools.
    pub tools: Vec<ToolContact>,
}

/// `palpate_msgs/msg/ToolCoupling` (`msg/msg/ToolCoupling.msg`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ToolCoupling {
    /// Tool name.
    pub name: String,
    /// Whether a device pose is held.
    pub has_device: bool,
    /// The device's last pose.
    pub device_pose: Pose,
    /// The simulated tool's pose.
    pub tool_pose: Pose,
    /// Simulated tool minus device position (m).
    pub offset: Vector3,
    /// Angle between the simulated tool and the device (rad).
    pub angle: f64,
    /// Force on the device after the limits (N).
    pub force: Vector3,
    /// Torque on the device about its origin after the limits (N m).
    pub torque: Vector3,
    /// The spring-damper's force before the limits (N).
    pub raw_force: Vector3,
    /// Whether a limit cut the output at this tick.
    pub saturated: bool,
    /// Ticks so far whose output a limit cut.
    pub saturated_ticks: u64,
    /// Coupling stiffness (N/m).
    pub stiffness: f64,
    /// Coupling damping (N s/m).
    pub damping: f64,
    /// `b - K T / 2 - B` (N s/m).
    pub passivity_margin: f64,
    /// The angular margin (N m s/rad).
    pub angular_passivity_margin: f64,
}

/// `palpate_msgs/msg/CouplingState` (`msg/msg/CouplingState.msg`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CouplingState {
    /// Header.
    pub header: Header,
    /// Loop tick.
    pub tick: u64,
    /// The coupled tools.
    pub tools: Vec<ToolCoupling>,
}

/// `palpate_msgs/msg/HapticAnswer` (`msg/msg/HapticAnswer.msg`): one wrench of the
/// haptic thread and what it was computed from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct HapticAnswer {
    /// The pose's stamp; the tool's name as frame.
    pub header: Header,
    /// Tick of the step whose local model answered (0: none yet).
    pub tick: u64,
    /// Age of that model when it answered (s).
    pub tau: f64,
    /// The device's position (m).
    pub position: Point,
    /// The device's velocity (m/s).
    pub velocity: Vector3,
    /// The wrench sent.
    pub wrench: Wrench,
}

impl HapticAnswer {
    /// The wrench it sends.
    pub fn wrench_stamped(&self) -> WrenchStamped {
        WrenchStamped {
            header: self.header.clone(),
            wrench: self.wrench,
        }
    }
}

/// `std_srvs/srv/Trigger` request (an empty message carries one placeholder byte).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerRequest {
    /// Placeholder of an empty ROS 2 message.
    pub structure_needs_at_least_one_member: u8,
}

/// `std_srvs/srv/Trigger` response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerResponse {
    /// Whether it worked.
    pub success: bool,
    /// What happened.
    pub message: String,
}

/// `std_srvs/srv/SetBool` request.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SetBoolRequest {
    /// The value.
    pub data: bool,
}

/// `std_srvs/srv/SetBool` response.
pub type SetBoolResponse = TriggerResponse;

impl ros2_client::Message for TriggerRequest {}
impl ros2_client::Message for TriggerResponse {}
impl ros2_client::Message for SetBoolRequest {}

/// `rosgraph_msgs/msg/Clock`: the simulated time, one per tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    /// Simulated time.
    pub clock: Time,
}

/// `palpate_msgs/msg/LoopEvent` (`msg/msg/LoopEvent.msg`): one decision of the loop
/// that depends on the outside world, at the tick whose step it precedes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LoopEvent {
    /// Tick of the step that follows the event (the outputs of that step carry it).
    pub tick: u64,
    /// One of the `LoopEvent::*` kinds.
    pub kind: u8,
    /// Tool it concerns (empty for reset, pause and resume).
    pub tool: String,
    /// For `POSE`: the pose as received, which the loop took at this tick.
    pub pose: PoseStamped,
    /// For `PARAMETER`: the parameter set (a ROS 2 parameter name of the node).
    pub parameter: String,
    /// For `PARAMETER`: its new value.
    pub value: f64,
}

impl LoopEvent {
    /// The loop took a streamed tool's latest pose.
    pub const POSE: u8 = 0;
    /// The loop retracted a tool whose poses stopped.
    pub const RETRACT: u8 = 1;
    /// The reset service returned the tissue to rest.
    pub const RESET: u8 = 2;
    /// The pause service paused the loop.
    pub const PAUSE: u8 = 3;
    /// The pause service resumed it.
    pub const RESUME: u8 = 4;
    /// A parameter was set ([`crate::session::params`]).
    pub const PARAMETER: u8 = 5;

    /// Decodes a recorded loop event, also one recorded before `PARAMETER` existed
    /// (without the `parameter` and `value` fields at the end).
    pub fn from_cdr(data: &[u8]) -> Result<LoopEvent, schema::CdrError> {
        /// The layout of the recordings before `PARAMETER`.
        #[derive(Deserialize)]
        struct Before {
            tick: u64,
            kind: u8,
            tool: String,
            pose: PoseStamped,
        }
        schema::from_cdr::<LoopEvent>(data).or_else(|e| {
            let b: Before = schema::from_cdr(data).map_err(|_| e)?;
            Ok(LoopEvent {
                tick: b.tick,
                kind: b.kind,
                tool: b.tool,
                pose: b.pose,
                ..LoopEvent::default()
            })
        })
    }
}
