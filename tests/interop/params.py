"""The node's ROS 2 parameters (issue 16, item 3), from an independent Cyclone DDS
client calling the `rcl_interfaces` services as `ros2 param` does through rclpy on
rmw_cyclonedds (topics `rq/<node>/<service>Request` and `rr/<node>/<service>Reply`,
types `rcl_interfaces::srv::dds_::<Service>_Request_` and `_Response_`, the request
id in front). In `.ci/run`, loopback only, inside `unshare -n`.

`palpate serve --scene box_demo --record` (the scripted probe presses the block):
1. `list_parameters` names the material, damping, constraint, substep and tool
   contact parameters, and the read-only `rate` and `mesh_rate`;
2. `describe_parameters` gives each its type, description, range, read-only flag;
3. `get_parameters` and `get_parameter_types` give the scene's values and types;
4. `set_parameters` changes Young's modulus (a double, and an integer as `ros2 param
   set` types one) and the constraint iterations; `get` reads the new values;
5. a value out of range, a read-only parameter, a wrong type and an unknown name are
   refused, each with its reason; an atomic set with one bad value sets nothing;
6. `/parameter_events` (`rt/parameter_events`,
   `rcl_interfaces::msg::dds_::ParameterEvent_`): first the startup event, as rclpy
   writes it when a node declares its parameters, every parameter with its value in
   `new_parameters` (the subscriber is made before the node starts: a volatile
   sample reaches only readers matched when it is written); then each accepted set
   with the values that changed and the node's full name, and a refused one not;
7. the recording holds each accepted set as a loop event (`PARAMETER`, name and
   value), and `palpate replay --verify` reproduces the session bit for bit;
8. `serve --scene box_rig --set material.model=springs` (a streamed, coupled probe,
   springs calibrated from Young's modulus): the spring law's constants and the
   coupling's gains are listed and described (range, the passivity bound in
   `additional_constraints`); a stiffness that breaks Colgate's bound and a spring
   constant where the law is undefined are refused with the reason; an atomic set
   that raises the stiffness and drops the damping to a passive end state is
   taken; the sets are recorded and replayed bit for bit.

Prints "params: N passed, M failed".
"""
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from types import new_class

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import ros_types as rt  # noqa: E402

rt.use_loopback_config()

from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, float64, int32, int64, sequence, uint8, uint32, uint64  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

import palpate_bin  # noqa: E402

NOT_SET, BOOL, INTEGER, DOUBLE, STRING = 0, 1, 2, 3, 4


@dataclass
class ParameterValue(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterValue_"):
    type: uint8 = 0
    bool_value: bool = False
    integer_value: int64 = 0
    double_value: float64 = 0.0
    string_value: str = ""
    byte_array_value: sequence[uint8] = field(default_factory=list)
    bool_array_value: sequence[bool] = field(default_factory=list)
    integer_array_value: sequence[int64] = field(default_factory=list)
    double_array_value: sequence[float64] = field(default_factory=list)
    string_array_value: sequence[str] = field(default_factory=list)


@dataclass
class Parameter(IdlStruct, typename="rcl_interfaces::msg::dds_::Parameter_"):
    name: str = ""
    value: ParameterValue = field(default_factory=ParameterValue)


@dataclass
class ParameterEvent(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterEvent_"):
    stamp: rt.Time = field(default_factory=rt.Time)
    node: str = ""
    new_parameters: sequence[Parameter] = field(default_factory=list)
    changed_parameters: sequence[Parameter] = field(default_factory=list)
    deleted_parameters: sequence[Parameter] = field(default_factory=list)


@dataclass
class SetParametersResult(IdlStruct, typename="rcl_interfaces::msg::dds_::SetParametersResult_"):
    successful: bool = False
    reason: str = ""


@dataclass
class FloatingPointRange(IdlStruct, typename="rcl_interfaces::msg::dds_::FloatingPointRange_"):
    from_value: float64 = 0.0
    to_value: float64 = 0.0
    step: float64 = 0.0


@dataclass
class IntegerRange(IdlStruct, typename="rcl_interfaces::msg::dds_::IntegerRange_"):
    from_value: int64 = 0
    to_value: int64 = 0
    step: uint64 = 0


@dataclass
class ParameterDescriptor(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterDescriptor_"):
    name: str = ""
    type: uint8 = 0
    description: str = ""
    additional_constraints: str = ""
    read_only: bool = False
    dynamic_typing: bool = False
    floating_point_range: sequence[FloatingPointRange] = field(default_factory=list)
    integer_range: sequence[IntegerRange] = field(default_factory=list)


@dataclass
class ListParametersResult(IdlStruct, typename="rcl_interfaces::msg::dds_::ListParametersResult_"):
    names: sequence[str] = field(default_factory=list)
    prefixes: sequence[str] = field(default_factory=list)


def service(name, request_fields, response_fields):
    """A request and a response type of rcl_interfaces/srv/<name>, with the request id
    (client guid prefix and sequence number) rmw_cyclonedds puts in front."""
    head = {"guid": array[uint8, 8], "seq_high": int32, "seq_low": uint32}
    types = []
    for suffix, fields in (("Request", request_fields), ("Response", response_fields)):

        def body(ns, fields=fields):
            # IdlMeta's __prepare__ made ns (with the typename); fill it as a class body would.
            ns["__annotations__"].update(head)
            ns["__annotations__"].update({k: t for k, (t, _d) in fields.items()})
            ns["guid"] = field(default_factory=lambda: [0] * 8)
            ns["seq_high"] = 0
            ns["seq_low"] = 0
            for k, (_t, d) in fields.items():
                ns[k] = field(default_factory=d)

        cls = new_class(f"{name}_{suffix}", (IdlStruct,), {"typename": f"rcl_interfaces::srv::dds_::{name}_{suffix}_"}, body)
        types.append(dataclass(cls))
    return types


ListReq, ListResp = service("ListParameters", {"prefixes": (sequence[str], list), "depth": (uint64, int)}, {"result": (ListParametersResult, ListParametersResult)})
GetReq, GetResp = service("GetParameters", {"names": (sequence[str], list)}, {"values": (sequence[ParameterValue], list)})
TypesReq, TypesResp = service("GetParameterTypes", {"names": (sequence[str], list)}, {"types": (sequence[uint8], list)})
DescReq, DescResp = service("DescribeParameters", {"names": (sequence[str], list)}, {"descriptors": (sequence[ParameterDescriptor], list)})
SetReq, SetResp = service("SetParameters", {"parameters": (sequence[Parameter], list)}, {"results": (sequence[SetParametersResult], list)})
AtomicReq, AtomicResp = service("SetParametersAtomically", {"parameters": (sequence[Parameter], list)}, {"result": (SetParametersResult, SetParametersResult)})

BIN = palpate_bin.find()
SCENE = os.path.join(ROOT, "launch_configs", "scenes", "box_demo.yaml")
TMP = tempfile.mkdtemp()
REC = os.path.join(TMP, "params.mcap")
failures, passed = [], []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    (passed if ok else failures).append(what)


dp = DomainParticipant(0)
qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10))
clients = {}
# Watch /parameter_events as `ros2 param` and rqt do, from before the node starts
# (rclpy's parameter events QoS: reliable, volatile, keep last 1000).
events_qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.Durability.Volatile, Policy.History.KeepLast(1000))
events_reader = DataReader(dp, Topic(dp, "rt/parameter_events", ParameterEvent), qos=events_qos)
server = subprocess.Popen([BIN, "serve", "--scene", SCENE, "--duration", "12", "--record", REC], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def call(srv, req_type, resp_type, req, seconds=8):
    """Calls /palpate/palpate/<srv> once and returns its reply (None without one)."""
    if srv not in clients:
        clients[srv] = rt.ServiceClient(dp, f"palpate/palpate/{srv}", req_type, resp_type, qos, [7, 7, 7, 7, 1, 2, 3, 4])
    return clients[srv].call(req, seconds)


def double(v):
    return ParameterValue(type=DOUBLE, double_value=v)


def integer(v):
    return ParameterValue(type=INTEGER, integer_value=v)


# 1. list
lst = call("list_parameters", ListReq, ListResp, ListReq())
names = list(lst.result.names) if lst else []
want = {"material.young_modulus", "material.poisson_ratio", "material.damping.b0", "material.drag", "constraints.length.tau0", "constraints.iterations", "solver.substeps", "tools.probe.contact.compliance", "tools.probe.contact.margin", "rate", "mesh_rate"}
check(want <= set(names), f"list_parameters: {len(names)} parameters ({names})")

# 2. describe
d = call("describe_parameters", DescReq, DescResp, DescReq(names=["material.young_modulus", "constraints.iterations", "rate"]))
ds = {x.name: x for x in d.descriptors} if d else {}
ym, it, rate = ds.get("material.young_modulus"), ds.get("constraints.iterations"), ds.get("rate")
check(ym is not None and ym.type == DOUBLE and not ym.read_only and "Pa" in ym.description and [(r.from_value, r.to_value) for r in ym.floating_point_range] == [(10.0, 1.0e7)], f"describe: Young's modulus a double in [10, 1e7] Pa, settable ({ym})")
check(it is not None and it.type == INTEGER and [(r.from_value, r.to_value, r.step) for r in it.integer_range] == [(1, 100, 1)], f"describe: constraint iterations an integer in [1, 100] ({it})")
check(rate is not None and rate.read_only and "restart" in rate.additional_constraints, f"describe: rate is read-only ({rate})")

# 3. get and types
g = call("get_parameters", GetReq, GetResp, GetReq(names=["material.young_modulus", "constraints.iterations", "nope"]))
vals = list(g.values) if g else []
check(len(vals) == 3 and vals[0].type == DOUBLE and vals[0].double_value == 5000.0 and vals[1].type == INTEGER and vals[1].integer_value == 4 and vals[2].type == NOT_SET, f"get_parameters: the scene's values (E {vals[0].double_value if vals else None} Pa, iterations {vals[1].integer_value if len(vals) > 1 else None}), NOT_SET for an unknown name")
ty = call("get_parameter_types", TypesReq, TypesResp, TypesReq(names=["material.poisson_ratio", "solver.substeps", "nope"]))
check(ty is not None and list(ty.types) == [DOUBLE, INTEGER, NOT_SET], f"get_parameter_types ({list(ty.types) if ty else None})")

# The startup event: every parameter with the value `get` gives.
pev = []
end = time.monotonic() + 5
while time.monotonic() < end and not pev:
    pev = [e for e in events_reader.take(N=100) if isinstance(e, ParameterEvent)]
    time.sleep(0.05)
everything = call("get_parameters", GetReq, GetResp, GetReq(names=names))
want_new = [(n, (v.type, v.double_value, v.integer_value)) for n, v in zip(names, everything.values if everything else [])]
got_new = [(p.name, (p.value.type, p.value.double_value, p.value.integer_value)) for p in pev[0].new_parameters] if pev else []
check(len(pev) == 1 and sorted(got_new) == sorted(want_new) and len(got_new) == len(names) and not pev[0].changed_parameters and not pev[0].deleted_parameters and pev[0].node == "/palpate/palpate" and pev[0].stamp.sec > 1.7e9,
      f"/parameter_events at startup: one event listing all {len(got_new)} parameters in new_parameters with their values ({len(pev)} events; {got_new[:3]}...)")

# 4. set, then get
s = call("set_parameters", SetReq, SetResp, SetReq(parameters=[Parameter("material.young_modulus", double(6000.0)), Parameter("constraints.iterations", integer(6))]))
res = list(s.results) if s else []
check(len(res) == 2 and all(r.successful for r in res), f"set_parameters: Young's modulus 6000 Pa and 6 iterations accepted ({res})")
time.sleep(1.0)
s2 = call("set_parameters", SetReq, SetResp, SetReq(parameters=[Parameter("material.young_modulus", integer(7000))]))
check(s2 is not None and s2.results[0].successful, "an integer for a double parameter is taken, as `ros2 param set` types 7000")
g = call("get_parameters", GetReq, GetResp, GetReq(names=["material.young_modulus", "constraints.iterations"]))
check(g is not None and g.values[0].double_value == 7000.0 and g.values[1].integer_value == 6, f"get_parameters reads the new values ({[v.double_value or v.integer_value for v in g.values] if g else None})")

# 5. refusals, each with its reason
bad = call("set_parameters", SetReq, SetResp, SetReq(parameters=[
    Parameter("material.poisson_ratio", double(0.7)),
    Parameter("rate", double(500.0)),
    Parameter("solver.substeps", double(2.5)),
    Parameter("no.such", double(1.0)),
    Parameter("constraints.iterations", integer(0)),
]))
reasons = [r.reason for r in bad.results] if bad else []
for r in reasons:
    print("     refused:", r)
check(len(reasons) == 5 and not any(r.successful for r in bad.results)
      and "[0, 0.49]" in reasons[0] and "read-only" in reasons[1] and "type" in reasons[2] and "no parameter 'no.such'" in reasons[3] and "whole number in [1, 100]" in reasons[4],
      "out of range, read-only, wrong type, unknown and below range: refused with the reason")
a = call("set_parameters_atomically", AtomicReq, AtomicResp, AtomicReq(parameters=[Parameter("material.drag", double(10.0)), Parameter("material.poisson_ratio", double(-1.0))]))
g = call("get_parameters", GetReq, GetResp, GetReq(names=["material.drag"]))
check(a is not None and not a.result.successful and "[0, 0.49]" in a.result.reason and g is not None and g.values[0].double_value == 20.0, f"an atomic set with a bad value sets nothing ({a.result.reason if a else None}; drag still {g.values[0].double_value if g else None})")

# 6. the parameter events: one per accepted set, none for the refused ones
time.sleep(0.5)
pev = [e for e in events_reader.take(N=100) if isinstance(e, ParameterEvent)]
seen = [[(p.name, p.value.double_value if p.value.type == DOUBLE else p.value.integer_value) for p in e.changed_parameters] for e in pev]
check(seen == [[("material.young_modulus", 6000.0), ("constraints.iterations", 6)], [("material.young_modulus", 7000.0)]] and all(e.node == "/palpate/palpate" and not e.new_parameters and not e.deleted_parameters and e.stamp.sec > 1.7e9 for e in pev),
      f"/parameter_events: an event per accepted set, with the changed values, the node's name and a wall-clock stamp ({seen}, {[e.node for e in pev]})")
_out, err = server.communicate(timeout=60)
check(server.returncode == 0, f"the server exits cleanly (rc {server.returncode})")
if server.returncode != 0:
    print(err[-3000:])

# 6. recorded and replayed
events = []
with open(REC, "rb") as f:
    for _s, ch, _m, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/palpate/loop/events"]):
        if msg.kind == 5:
            events.append((msg.tick, msg.parameter, msg.value))
check([(p, v) for _t, p, v in events] == [("material.young_modulus", 6000.0), ("constraints.iterations", 6.0), ("material.young_modulus", 7000.0)] and events[0][0] == events[1][0] and events[2][0] > events[0][0],
      f"the recording holds the three accepted sets as loop events, the first two at one tick ({events})")
v = subprocess.run([BIN, "replay", REC, "--verify"], capture_output=True, text=True, timeout=300, cwd=ROOT)
rep = json.loads(v.stdout) if v.returncode == 0 else {}
check(v.returncode == 0 and rep.get("compared_by_topic", {}).get("/palpate/tool/probe/wrench", 0) > 5000, f"replay --verify: bit for bit with the sets ({v.stderr.strip()[-300:] if v.returncode else rep.get('compared_by_topic')})")

csvd = os.path.join(TMP, "csv")
x = subprocess.run([BIN, "mcap", "export", REC, "--csv", csvd], capture_output=True, text=True, timeout=300, cwd=ROOT)
rows = []
if x.returncode == 0:
    import csv

    with open(os.path.join(csvd, "events.csv"), newline="") as f:
        rows = [r for r in csv.DictReader(f, strict=True) if r["kind"] == "parameter"]
check([(r["parameter"], float(r["value"])) for r in rows] == [(p, v) for _t, p, v in events], f"mcap export --csv: the sets in events.csv ({[(r['tick'], r['parameter'], r['value']) for r in rows]})")

# 8. The spring law and the coupling's gains, on box_rig with the springs material.
REC2 = os.path.join(TMP, "rig.mcap")
RIG = os.path.join(ROOT, "launch_configs", "scenes", "box_rig.yaml")
clients.clear()
rig = subprocess.Popen([BIN, "serve", "--scene", RIG, "--set", "material.model=springs", "--duration", "8", "--record", REC2], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
K, B = "tools.probe.coupling.stiffness", "tools.probe.coupling.damping"
lst = call("list_parameters", ListReq, ListResp, ListReq())
names = set(lst.result.names) if lst else set()
want = {K, B, "tools.probe.coupling.damping_ratio", "tools.probe.coupling.angular_stiffness", "tools.probe.coupling.angular_damping", "material.spring.k2_over_k1", "material.spring.dl_c"}
check(want <= names and "material.spring.k1" not in names, f"list_parameters: the coupling's gains and the calibrated law's constants ({sorted(n for n in names if 'coupling' in n or 'spring' in n)})")
d = call("describe_parameters", DescReq, DescResp, DescReq(names=[K, "material.spring.dl_c"]))
ds = {x.name: x for x in d.descriptors} if d else {}
k, dl = ds.get(K), ds.get("material.spring.dl_c")
check(k is not None and k.type == DOUBLE and [(r.from_value, r.to_value) for r in k.floating_point_range] == [(0.0, 1000.0)] and "b = 0.5 N s/m" in k.additional_constraints and "N/m" in k.description,
      f"describe: the stiffness in [0, K_max = 1000] N/m, the passivity bound in additional_constraints ({k.additional_constraints if k else None})")
check(dl is not None and [(r.from_value, r.to_value) for r in dl.floating_point_range] == [(0.0, math.inf)] and "> 0" in dl.additional_constraints, f"describe: dl_c in [0, inf] and > 0 ({dl})")
g = call("get_parameters", GetReq, GetResp, GetReq(names=[K, B]))
check(g is not None and [v.double_value for v in g.values] == [500.0, 0.125], f"get_parameters: the gains chosen from the device's limits ({[v.double_value for v in g.values] if g else None})")
bad = call("set_parameters", SetReq, SetResp, SetReq(parameters=[Parameter(K, double(1000.0)), Parameter("material.spring.dl_c", double(0.0))]))
reasons = [r.reason for r in bad.results] if bad else []
for r in reasons:
    print("     refused:", r)
check(len(reasons) == 2 and not any(r.successful for r in bad.results) and "not passive" in reasons[0] and "b = 0.500000 N s/m" in reasons[0] and "(0, inf]" in reasons[1],
      "a stiffness that breaks the passivity bound and dl_c = 0 are refused with the reason")
a = call("set_parameters_atomically", AtomicReq, AtomicResp, AtomicReq(parameters=[Parameter(K, double(900.0)), Parameter(B, double(0.0))]))
s3 = call("set_parameters", SetReq, SetResp, SetReq(parameters=[Parameter("material.spring.dl_c", double(5e-4))]))
g = call("get_parameters", GetReq, GetResp, GetReq(names=[K, B, "material.spring.dl_c"]))
check(a is not None and a.result.successful and s3 is not None and s3.results[0].successful and g is not None and [v.double_value for v in g.values] == [900.0, 0.0, 5e-4],
      f"an atomic set raising K to 900 N/m and B to 0 (passive at the end) is taken, and dl_c = 0.5 mm ({a.result.reason if a else None}; {[v.double_value for v in g.values] if g else None})")
_out, err = rig.communicate(timeout=60)
check(rig.returncode == 0, f"the box_rig server exits cleanly (rc {rig.returncode})")
if rig.returncode != 0:
    print(err[-3000:])
events = []
with open(REC2, "rb") as f:
    for _s, ch, _m, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/palpate/loop/events"]):
        if msg.kind == 5:
            events.append((msg.tick, msg.parameter, msg.value))
check([(p, v) for _t, p, v in events] == [(K, 900.0), (B, 0.0), ("material.spring.dl_c", 5e-4)] and events[0][0] == events[1][0],
      f"the recording holds the coupling and spring sets as loop events, the atomic pair at one tick ({events})")
v = subprocess.run([BIN, "replay", REC2, "--verify"], capture_output=True, text=True, timeout=300, cwd=ROOT)
rep = json.loads(v.stdout) if v.returncode == 0 else {}
check(v.returncode == 0 and rep.get("compared_by_topic", {}).get("/palpate/mesh/state", 0) > 100, f"replay --verify: bit for bit with the coupling and spring sets ({v.stderr.strip()[-300:] if v.returncode else rep.get('compared_by_topic')})")

print(f"params: {len(passed)} passed, {len(failures)} failed")
sys.exit(1 if failures else 0)
