"""ROS 2 message types for the Cyclone DDS Python binding, named as rclpy names them
on the wire (`pkg::msg::dds_::Type_`, plain final structs), so that this client is
wire-compatible with rclpy and with Palpate's node."""
import time
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint8, uint32, uint64


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Wrench(IdlStruct, typename="geometry_msgs::msg::dds_::Wrench_"):
    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)


@dataclass
class WrenchStamped(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    header: Header = field(default_factory=Header)
    wrench: Wrench = field(default_factory=Wrench)


@dataclass
class ColorRGBA(IdlStruct, typename="std_msgs::msg::dds_::ColorRGBA_"):
    r: float32 = 0.0
    g: float32 = 0.0
    b: float32 = 0.0
    a: float32 = 0.0


@dataclass
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header = field(default_factory=Header)
    format: str = ""
    data: sequence[uint8] = field(default_factory=list)


@dataclass
class UVCoordinate(IdlStruct, typename="visualization_msgs::msg::dds_::UVCoordinate_"):
    u: float32 = 0.0
    v: float32 = 0.0


@dataclass
class MeshFile(IdlStruct, typename="visualization_msgs::msg::dds_::MeshFile_"):
    filename: str = ""
    data: sequence[uint8] = field(default_factory=list)


@dataclass
class Marker(IdlStruct, typename="visualization_msgs::msg::dds_::Marker_"):
    header: Header = field(default_factory=Header)
    ns: str = ""
    id: int32 = 0
    type: int32 = 0
    action: int32 = 0
    pose: Pose = field(default_factory=Pose)
    scale: Vector3 = field(default_factory=Vector3)
    color: ColorRGBA = field(default_factory=ColorRGBA)
    lifetime: Duration = field(default_factory=Duration)
    frame_locked: bool = False
    points: sequence[Point] = field(default_factory=list)
    colors: sequence[ColorRGBA] = field(default_factory=list)
    texture_resource: str = ""
    texture: CompressedImage = field(default_factory=CompressedImage)
    uv_coordinates: sequence[UVCoordinate] = field(default_factory=list)
    text: str = ""
    mesh_resource: str = ""
    mesh_file: MeshFile = field(default_factory=MeshFile)
    mesh_use_embedded_materials: bool = False


@dataclass
class MarkerArray(IdlStruct, typename="visualization_msgs::msg::dds_::MarkerArray_"):
    markers: sequence[Marker] = field(default_factory=list)


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped] = field(default_factory=list)


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str = ""
    value: str = ""


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8 = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: sequence[KeyValue] = field(default_factory=list)


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header = field(default_factory=Header)
    status: sequence[DiagnosticStatus] = field(default_factory=list)


@dataclass
class DeformedMesh(IdlStruct, typename="palpate_msgs::msg::dds_::DeformedMesh_"):
    header: Header = field(default_factory=Header)
    tick: uint64 = 0
    positions: sequence[float32] = field(default_factory=list)


@dataclass
class MeshTopology(IdlStruct, typename="palpate_msgs::msg::dds_::MeshTopology_"):
    header: Header = field(default_factory=Header)
    node_count: uint32 = 0
    surface_triangles: sequence[uint32] = field(default_factory=list)
    tetrahedra: sequence[uint32] = field(default_factory=list)
    rest_positions: sequence[float32] = field(default_factory=list)


@dataclass
class ToolContact(IdlStruct, typename="palpate_msgs::msg::dds_::ToolContact_"):
    name: str = ""
    active: bool = False
    contact_points: uint32 = 0
    depth: float64 = 0.0
    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)
    max_force: float64 = 0.0


@dataclass
class ContactState(IdlStruct, typename="palpate_msgs::msg::dds_::ContactState_"):
    header: Header = field(default_factory=Header)
    tick: uint64 = 0
    tools: sequence[ToolContact] = field(default_factory=list)


@dataclass
class ToolCoupling(IdlStruct, typename="palpate_msgs::msg::dds_::ToolCoupling_"):
    name: str = ""
    has_device: bool = False
    device_pose: Pose = field(default_factory=Pose)
    tool_pose: Pose = field(default_factory=Pose)
    offset: Vector3 = field(default_factory=Vector3)
    angle: float64 = 0.0
    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)
    raw_force: Vector3 = field(default_factory=Vector3)
    saturated: bool = False
    saturated_ticks: uint64 = 0
    stiffness: float64 = 0.0
    damping: float64 = 0.0
    passivity_margin: float64 = 0.0
    angular_passivity_margin: float64 = 0.0


@dataclass
class CouplingState(IdlStruct, typename="palpate_msgs::msg::dds_::CouplingState_"):
    header: Header = field(default_factory=Header)
    tick: uint64 = 0
    tools: sequence[ToolCoupling] = field(default_factory=list)


# Services as rmw_cyclonedds puts them on the wire: each request and reply starts with
# a header (the last 8 bytes of the client GUID, the sequence number in two halves).
@dataclass
class Trigger_Request(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Request_"):
    guid: array[uint8, 8] = field(default_factory=lambda: [0] * 8)
    seq_high: int32 = 0
    seq_low: uint32 = 0
    structure_needs_at_least_one_member: uint8 = 0


@dataclass
class Trigger_Response(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Response_"):
    guid: array[uint8, 8] = field(default_factory=lambda: [0] * 8)
    seq_high: int32 = 0
    seq_low: uint32 = 0
    success: bool = False
    message: str = ""


@dataclass
class SetBool_Request(IdlStruct, typename="std_srvs::srv::dds_::SetBool_Request_"):
    guid: array[uint8, 8] = field(default_factory=lambda: [0] * 8)
    seq_high: int32 = 0
    seq_low: uint32 = 0
    data: bool = False


@dataclass
class SetBool_Response(IdlStruct, typename="std_srvs::srv::dds_::SetBool_Response_"):
    guid: array[uint8, 8] = field(default_factory=lambda: [0] * 8)
    seq_high: int32 = 0
    seq_low: uint32 = 0
    success: bool = False
    message: str = ""


# Cyclone restricted to loopback: interface lo, no multicast, peer 127.0.0.1.
LOOPBACK_CONFIG = """<CycloneDDS><Domain id="any"><General>
<Interfaces><NetworkInterface name="lo"/></Interfaces>
<AllowMulticast>false</AllowMulticast></General>
<Discovery><Peers><Peer address="127.0.0.1"/></Peers>
<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>
</Discovery></Domain></CycloneDDS>"""


def wait_until(t):
    """Waits until time.time() reaches t: sleeps most of the wait, spins the last
    0.3 ms (a rig client paced at 1 kHz should not hog a core, nor oversleep)."""
    rest = t - time.time() - 3e-4
    if rest > 0:
        time.sleep(rest)
    while time.time() < t:
        pass


def pack_pose(sec, nanosec, x, y, z):
    """A geometry_msgs/PoseStamped as Cyclone's Python binding serialises it (XCDR1
    little endian), frame_id "world", identity orientation: the encapsulation
    header, the stamp, the string (length with its NUL, then 6 bytes of padding to
    the doubles' 8), position and orientation. `RawWriter` checks it against the
    binding's own serialiser before using it."""
    import struct

    return b"\x00\x01\x00\x00" + struct.pack("<iII6s6x7d", sec, nanosec, 6, b"world\0", x, y, z, 0.0, 0.0, 0.0, 1.0)


class RawWriter:
    """Writes pre-serialised PoseStamped samples through the binding's C layer.

    The binding serialises in Python (about 50 us a sample here): enough for 1 kHz,
    most of a core at 8 kHz, and a flood tops out near 20 kHz. Packed by
    `pack_pose` and handed to `ddspy_write`, a sample costs about 1 us. Falls back to
    the public `write` where the binding has no C layer of that name."""

    def __init__(self, writer):
        self.writer = writer
        try:
            from cyclonedds._clayer import ddspy_write

            self.raw = ddspy_write
        except ImportError:
            self.raw = None
        probe = PoseStamped(header=Header(stamp=Time(sec=1234, nanosec=5678), frame_id="world"), pose=Pose(position=Point(0.01, -0.02, 0.03)))
        assert pack_pose(1234, 5678, 0.01, -0.02, 0.03) == probe.serialize(), "pack_pose disagrees with the binding's serialiser"

    def write_bytes(self, data, sec, nanosec, xyz):
        """Writes `data` (from pack_pose(sec, nanosec, *xyz)) raw, or the same
        sample through the public API."""
        if self.raw is not None:
            ret = self.raw(self.writer._ref, data)
            if ret < 0:
                raise RuntimeError(f"write failed ({ret})")
        else:
            self.writer.write(PoseStamped(header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id="world"), pose=Pose(position=Point(*xyz))))

    def write(self, sec, nanosec, x, y, z):
        self.write_bytes(pack_pose(sec, nanosec, x, y, z), sec, nanosec, (x, y, z))


def take_count(reader, n=1000):
    """Takes up to `n` samples from `reader` and returns how many held data, without
    deserialising them (through the binding's C layer where it has one)."""
    try:
        from cyclonedds._clayer import ddspy_take
        from cyclonedds.core import InstanceState, SampleState, ViewState
    except ImportError:
        return len(reader.take(N=n))
    ret = ddspy_take(reader._ref, SampleState.Any | ViewState.Any | InstanceState.Any, n)
    if isinstance(ret, int):
        raise RuntimeError(f"take failed ({ret})")
    return sum(1 for _, info in ret if info.valid_data)


def use_loopback_config():
    """Points Cyclone DDS at LOOPBACK_CONFIG (call before importing cyclonedds.domain)."""
    import os
    import tempfile

    cfg = tempfile.NamedTemporaryFile("w", suffix=".xml", delete=False)
    cfg.write(LOOPBACK_CONFIG)
    cfg.close()
    os.environ["CYCLONEDDS_URI"] = "file://" + cfg.name


class ServiceClient:
    """A ROS 2 service client as rclpy's is: wait for the service, send the request
    once, wait for the reply carrying its sequence number.

    It never sends a request twice. A client that resent after a slow reply (the first
    call to a service on a loaded machine can take over a second while discovery
    completes) would have a set-parameters or a reset carried out twice; rclpy does
    not resend, so neither does this."""

    def __init__(self, dp, name, req_type, resp_type, qos, guid):
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.writer = DataWriter(dp, Topic(dp, f"rq/{name}Request", req_type), qos=qos)
        self.reader = DataReader(dp, Topic(dp, f"rr/{name}Reply", resp_type), qos=qos)
        self.guid, self.seq = list(guid), 0

    def wait_for_service(self, seconds):
        """True once the server's request reader and reply writer are both matched,
        plus a short settle so that the server has matched this side too."""
        t0 = time.time()
        while time.time() - t0 < seconds:
            if self.writer.get_matched_subscriptions() and self.reader.get_matched_publications():
                time.sleep(0.2)
                return True
            time.sleep(0.01)
        return False

    def call(self, req, seconds=8):
        """The reply to `req`, or None when the service is not there or does not
        answer within `seconds`."""
        t0 = time.time()
        if not self.wait_for_service(seconds):
            return None
        self.seq += 1
        req.guid, req.seq_low = self.guid, self.seq
        self.writer.write(req)
        while time.time() - t0 < seconds:
            for resp in self.reader.take(N=10):
                if resp.seq_low == self.seq:
                    return resp
            time.sleep(0.01)
        return None
