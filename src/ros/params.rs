//! The node's ROS 2 parameters: the `rcl_interfaces` services rclpy serves for a node
//! (`<node>/list_parameters`, `get_parameters`, `get_parameter_types`,
//! `set_parameters`, `set_parameters_atomically`, `describe_parameters`), mapped on
//! DDS as the node's `--service-mapping` says (rmw_cyclonedds's by default), with the
//! message types of `ros2-client`'s `rcl_interfaces`.
//!
//! ros2-client 0.12 has a parameter server of its own, but it maps its services as
//! Fast DDS does whatever the node's mapping (`ServiceMapping::Enhanced`, a TODO in
//! its `Spinner`), so rclpy on Cyclone DDS cannot call it, and its descriptors carry
//! no description, range or read-only flag. The node turns it off and serves these.
//!
//! The parameters are [`crate::session::params`]'s (material, the springs law's
//! constants, damping, constraints, substeps, each tool's contact settings and a
//! coupled tool's gains) and the node's read-only `rate` and `mesh_rate`. A set is checked here for its type (an integer is taken for a double
//! parameter, as `ros2 param set` types `6000`), then sent to the loop, which checks
//! it against the session, applies it between two ticks as a loop event and records
//! it; the reply carries the loop's verdict (`successful`, or the reason).
//!
//! Each accepted set is then published on `/parameter_events`
//! (`rcl_interfaces/msg/ParameterEvent`, the parameters that changed, the node's
//! full name, the wall-clock stamp), as rclpy does, so `ros2 param` watchers, rqt
//! and a rosbag2 recording see the change. QoS as rclpy's parameter events: reliable,
//! volatile, the last 1000.
//!
//! At startup, as rclpy does when a node declares its parameters, one event lists
//! every parameter with its value in `new_parameters` ([`Startup::announce`]). A
//! volatile sample reaches only the readers matched when it is written, and RustDDS
//! matches a reader only once discovery with its participant is done (rclpy on
//! Cyclone DDS matches at once the readers its participant already knows), so the
//! node writes the startup event [`STARTUP_GRACE`] after the first subscriber of
//! `/parameter_events` has matched (time for the subscriber's side to match the
//! writer: a Cyclone DDS volatile reader drops a sample from a writer it has not
//! yet discovered), or after [`STARTUP_WAIT`] without one: a subscriber that was
//! there before the node started gets it. A later one does not, as with rclpy.
//! The changes are published after it, in order.

use crate::session::params::{Kind, Param};
use ros2_client::parameters::raw::{
    FloatingPointRange, IntegerRange, Parameter, ParameterDescriptor, ParameterEvent,
    ParameterValue, SetParametersResult,
};
use ros2_client::qos::{Durability, History, QosProfile, WhenFull};
use ros2_client::rcl_interfaces::{
    DescribeParametersRequest, DescribeParametersResponse, GetParameterTypesRequest,
    GetParameterTypesResponse, GetParametersRequest, GetParametersResponse, ListParametersRequest,
    ListParametersResponse, ListParametersResult, SetParametersAtomicallyResponse,
    SetParametersRequest, SetParametersResponse,
};
use ros2_client::{
    Message, MessageTypeName, Name, Node, Publisher, Server, ServiceMapping, ServiceTypeName,
};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long the node waits at most, at startup, for a first subscriber of
/// `/parameter_events` before it writes the startup event anyway.
pub const STARTUP_WAIT: Duration = Duration::from_secs(2);

/// How long after the first subscriber has matched the startup event is written:
/// the subscriber's side discovers the writer on its own time, and a volatile
/// reader (Cyclone DDS's) drops a sample from a writer it has not yet matched.
pub const STARTUP_GRACE: Duration = Duration::from_millis(500);

/// `rcl_interfaces/msg/ParameterType` codes.
const NOT_SET: u8 = 0;
const INTEGER: u8 = 2;
const DOUBLE: u8 = 3;

/// What the services ask the loop: set these (name, value) pairs, all or nothing when
/// `atomic`; the answer is one verdict per pair (`Err` with the reason).
pub type SetRequest = (
    Vec<(String, f64)>,
    bool,
    tokio::sync::oneshot::Sender<Vec<Result<(), String>>>,
);

/// The parameters as the services see them: descriptors and the values last set.
pub type Table = Arc<Mutex<Vec<Param>>>;

/// The node's read-only parameters (a change needs a restart).
pub fn node_params(rate: f64, mesh_rate: f64) -> Vec<Param> {
    let ro = |name: &str, description, value| Param {
        name: name.into(),
        description,
        kind: Kind::Double,
        min: 0.0,
        max: f64::MAX,
        read_only: true,
        exclusive_min: false,
        constraints: String::new(),
        value,
    };
    vec![
        ro(
            "mesh_rate",
            "rate of the mesh and viewer topics (Hz)",
            mesh_rate,
        ),
        ro("rate", "loop rate (Hz); one scene step per tick", rate),
    ]
}

fn type_code(k: Kind) -> u8 {
    match k {
        Kind::Double => DOUBLE,
        Kind::Integer => INTEGER,
    }
}

fn value_of(p: &Param) -> ParameterValue {
    let mut v = empty_value(type_code(p.kind));
    match p.kind {
        Kind::Double => v.double_value = p.value,
        Kind::Integer => v.int_value = p.value as i64,
    }
    v
}

fn empty_value(ptype: u8) -> ParameterValue {
    ParameterValue {
        ptype,
        boolean_value: false,
        int_value: 0,
        double_value: 0.0,
        string_value: String::new(),
        byte_array: vec![],
        bool_array: vec![],
        int_array: vec![],
        double_array: vec![],
        string_array: vec![],
    }
}

fn descriptor(p: &Param) -> ParameterDescriptor {
    let (floating_point_range, integer_range) = match (p.read_only, p.kind) {
        (true, _) => (vec![], vec![]),
        (false, Kind::Double) => (
            vec![FloatingPointRange {
                from_value: p.min,
                to_value: p.max,
                step: 0.0,
            }],
            vec![],
        ),
        (false, Kind::Integer) => (
            vec![],
            vec![IntegerRange {
                from_value: p.min as i64,
                to_value: p.max as i64,
                step: 1,
            }],
        ),
    };
    ParameterDescriptor {
        name: p.name.clone(),
        r#type: type_code(p.kind),
        description: p.description.into(),
        additional_constraints: if p.read_only {
            "read-only: set with the command line and restart".into()
        } else {
            p.constraints.clone()
        },
        read_only: p.read_only,
        dynamic_typing: false,
        floating_point_range,
        integer_range,
    }
}

/// The value of a set request for `p`, or why it is refused before the loop sees it.
fn requested(table: &[Param], name: &str, v: &ParameterValue) -> Result<f64, String> {
    let p = table.iter().find(|p| p.name == name).ok_or_else(|| {
        format!("no parameter '{name}' in this node (list_parameters names them)")
    })?;
    if p.read_only {
        return Err(format!(
            "parameter '{name}' is read-only: changing it needs a restart"
        ));
    }
    match (p.kind, v.ptype) {
        (Kind::Double, DOUBLE) => Ok(v.double_value),
        (Kind::Double, INTEGER) | (Kind::Integer, INTEGER) => Ok(v.int_value as f64),
        (k, t) => Err(format!(
            "parameter '{name}' is of type {}, not type {t} (rcl_interfaces/msg/ParameterType)",
            type_code(k)
        )),
    }
}

/// `ListParameters` as rclpy answers it: with no prefixes, the names with fewer than
/// `depth` dots (0: all); otherwise the names equal to a prefix or under `prefix.`.
fn list(table: &[Param], req: &ListParametersRequest) -> ListParametersResult {
    let within = |s: &str| req.depth == 0 || (s.matches('.').count() as u64) < req.depth;
    let mut result = ListParametersResult {
        names: vec![],
        prefixes: vec![],
    };
    for p in table {
        let n = p.name.as_str();
        let listed = if req.prefixes.is_empty() {
            within(n)
        } else {
            req.prefixes.iter().any(|pre| {
                n == pre
                    || n.strip_prefix(pre.as_str())
                        .and_then(|r| r.strip_prefix('.'))
                        .is_some_and(within)
            })
        };
        if listed {
            result.names.push(p.name.clone());
            if let Some((ns, _)) = n.rsplit_once('.') {
                if !result.prefixes.iter().any(|x| x == ns) {
                    result.prefixes.push(ns.to_string());
                }
            }
        }
    }
    result
}

fn server<Q: Message + Clone + 'static, P: Message + Clone + 'static>(
    node: &mut Node,
    mapping: ServiceMapping,
    node_fqn: &str,
    name: &str,
    ty: &str,
) -> anyhow::Result<Server<Q, P>> {
    let qos = ros2_client::qos::QosProfile::publisher_default()
        .reliability_reliable(ros2_client::qos::WhenFull::Fail)
        .history(ros2_client::qos::History::KeepLast { depth: 10 })
        .durability(ros2_client::qos::Durability::Volatile);
    let n = Name::new(node_fqn, name).map_err(|e| anyhow::anyhow!("{node_fqn}/{name}: {e:?}"))?;
    node.create_server::<Q, P>(
        mapping,
        &n,
        &ServiceTypeName::new("rcl_interfaces", ty),
        qos.clone(),
        qos,
    )
    .map_err(|e| anyhow::anyhow!("parameter service {name}: {e:?}"))
}

/// Creates the six services of `node` (fully qualified name `node_fqn`) and spawns
/// their tasks on `rt`; sets go to the loop through `to_loop`. Returns the startup
/// event, for the node to [`Startup::announce`] once it is up.
pub fn serve(
    node: &mut Node,
    rt: &tokio::runtime::Runtime,
    mapping: ServiceMapping,
    node_fqn: &str,
    table: Table,
    to_loop: std::sync::mpsc::Sender<SetRequest>,
) -> anyhow::Result<Startup> {
    let list_s: Server<ListParametersRequest, ListParametersResponse> =
        server(node, mapping, node_fqn, "list_parameters", "ListParameters")?;
    let get_s: Server<GetParametersRequest, GetParametersResponse> =
        server(node, mapping, node_fqn, "get_parameters", "GetParameters")?;
    let types_s: Server<GetParameterTypesRequest, GetParameterTypesResponse> = server(
        node,
        mapping,
        node_fqn,
        "get_parameter_types",
        "GetParameterTypes",
    )?;
    let describe_s: Server<DescribeParametersRequest, DescribeParametersResponse> = server(
        node,
        mapping,
        node_fqn,
        "describe_parameters",
        "DescribeParameters",
    )?;
    let set_s: Server<SetParametersRequest, SetParametersResponse> =
        server(node, mapping, node_fqn, "set_parameters", "SetParameters")?;
    let atomic_s: Server<SetParametersRequest, SetParametersAtomicallyResponse> = server(
        node,
        mapping,
        node_fqn,
        "set_parameters_atomically",
        "SetParametersAtomically",
    )?;
    let events_qos = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Fail)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 1000 });
    let events_topic = node
        .create_topic(
            &Name::new("/", "parameter_events")
                .map_err(|e| anyhow::anyhow!("topic /parameter_events: {e:?}"))?,
            MessageTypeName::new("rcl_interfaces", "ParameterEvent"),
            &events_qos,
        )
        .map_err(|e| anyhow::anyhow!("topic /parameter_events: {e:?}"))?;
    let publisher = Arc::new(
        node.create_publisher(&events_topic, Some(events_qos.clone()))
            .map_err(|e| anyhow::anyhow!("publisher /parameter_events: {e:?}"))?,
    );
    // The changes go out in order, after the startup event.
    let (changes, mut to_publish) = tokio::sync::mpsc::unbounded_channel::<ParameterEvent>();
    let (done, mut started) = tokio::sync::watch::channel(false);
    {
        let publisher = publisher.clone();
        rt.spawn(async move {
            // Err: the startup event was dropped unsent; the changes go out anyway.
            let _ = started.wait_for(|s| *s).await;
            while let Some(event) = to_publish.recv().await {
                if let Err(e) = publisher.publish(event) {
                    status!("palpate: /parameter_events not published: {e:?}");
                }
            }
        });
    }
    let events: Events = Arc::new((changes, node_fqn.to_string()));
    let startup = Startup {
        publisher,
        node: node_fqn.to_string(),
        params: snapshot_of(&table)
            .iter()
            .map(|p| Parameter {
                name: p.name.clone(),
                value: value_of(p),
            })
            .collect(),
        done,
    };
    let snapshot = snapshot_of;
    {
        let t = table.clone();
        rt.spawn(async move {
            loop {
                let (id, req) = super::node::next_request(&list_s, "list_parameters").await;
                let result = list(&snapshot(&t), &req);
                let _ = list_s
                    .async_send_response(id, ListParametersResponse { result })
                    .await;
            }
        });
    }
    {
        let t = table.clone();
        rt.spawn(async move {
            loop {
                let (id, req) = super::node::next_request(&get_s, "get_parameters").await;
                let tab = snapshot(&t);
                let values = req
                    .names
                    .iter()
                    .map(|n| match tab.iter().find(|p| p.name == *n) {
                        Some(p) => value_of(p),
                        None => empty_value(NOT_SET),
                    })
                    .collect();
                let _ = get_s
                    .async_send_response(id, GetParametersResponse { values })
                    .await;
            }
        });
    }
    {
        let t = table.clone();
        rt.spawn(async move {
            loop {
                let (id, req) = super::node::next_request(&types_s, "get_parameter_types").await;
                let tab = snapshot(&t);
                let values = req
                    .names
                    .iter()
                    .map(|n| {
                        tab.iter()
                            .find(|p| p.name == *n)
                            .map_or(NOT_SET, |p| type_code(p.kind))
                    })
                    .collect();
                let _ = types_s
                    .async_send_response(id, GetParameterTypesResponse { values })
                    .await;
            }
        });
    }
    {
        let t = table.clone();
        rt.spawn(async move {
            loop {
                let (id, req) = super::node::next_request(&describe_s, "describe_parameters").await;
                let tab = snapshot(&t);
                // As rclpy: an unknown name is an error; the reply is then empty.
                let values = req
                    .names
                    .iter()
                    .map(|n| tab.iter().find(|p| p.name == *n).map(descriptor))
                    .collect::<Option<Vec<_>>>()
                    .unwrap_or_default();
                let _ = describe_s
                    .async_send_response(id, DescribeParametersResponse { values })
                    .await;
            }
        });
    }
    {
        let (t, tx, ev) = (table.clone(), to_loop.clone(), events.clone());
        rt.spawn(async move {
            loop {
                let (id, req) = super::node::next_request(&set_s, "set_parameters").await;
                let results = set(&t, &tx, &ev, &req, false).await;
                let _ = set_s
                    .async_send_response(id, SetParametersResponse { results })
                    .await;
            }
        });
    }
    {
        let (t, tx, ev) = (table, to_loop, events);
        rt.spawn(async move {
            loop {
                let (id, req) =
                    super::node::next_request(&atomic_s, "set_parameters_atomically").await;
                let results = set(&t, &tx, &ev, &req, true).await;
                // The first refusal with a reason of its own (not "not set: another
                // parameter ... was refused").
                let first_own = results
                    .iter()
                    .position(|r| !r.successful && !r.reason.starts_with("not set:"));
                let result = first_own
                    .or_else(|| results.iter().position(|r| !r.successful))
                    .map(|i| results[i].clone())
                    .unwrap_or(SetParametersResult {
                        successful: true,
                        reason: String::new(),
                    });
                let _ = atomic_s
                    .async_send_response(id, SetParametersAtomicallyResponse { result })
                    .await;
            }
        });
    }
    Ok(startup)
}

fn snapshot_of(t: &Table) -> Vec<Param> {
    t.lock().map(|v| v.clone()).unwrap_or_default()
}

/// The startup event: every parameter with its value at startup, in
/// `new_parameters`.
pub struct Startup {
    publisher: Arc<Publisher<ParameterEvent>>,
    node: String,
    params: Vec<Parameter>,
    done: tokio::sync::watch::Sender<bool>,
}

impl Startup {
    /// Writes the startup event on `/parameter_events` [`STARTUP_GRACE`] after a
    /// first subscriber has matched, or after [`STARTUP_WAIT`] (sooner when `give_up` says so: the loop
    /// has ended), then lets the changes follow. `node` is the node that made the
    /// services (its spinner tracks the matches). Returns whether a subscriber had
    /// matched.
    pub fn announce(
        self,
        node: &Node,
        rt: &tokio::runtime::Runtime,
        give_up: impl Fn() -> bool,
    ) -> bool {
        let deadline = Instant::now() + STARTUP_WAIT;
        let matched = rt.block_on(async {
            let mut wait = std::pin::pin!(self.publisher.wait_for_subscription(node));
            loop {
                if tokio::time::timeout(Duration::from_millis(20), &mut wait)
                    .await
                    .is_ok()
                {
                    tokio::time::sleep(STARTUP_GRACE).await;
                    return true;
                }
                if Instant::now() >= deadline || give_up() {
                    return false;
                }
            }
        });
        let event = ParameterEvent {
            stamp: ros2_client::builtin_interfaces::Time::now(),
            node: self.node.clone(),
            new_parameters: self.params,
            changed_parameters: Vec::new(),
            deleted_parameters: Vec::new(),
        };
        if let Err(e) = self.publisher.publish(event) {
            status!("palpate: /parameter_events (startup) not published: {e:?}");
        }
        let _ = self.done.send(true);
        matched
    }
}

/// One verdict per parameter of `req`: refused here (unknown, read-only, wrong type)
/// or by the loop, or applied by it (and then the table updated).
async fn set(
    table: &Table,
    to_loop: &std::sync::mpsc::Sender<SetRequest>,
    events: &Events,
    req: &SetParametersRequest,
    atomic: bool,
) -> Vec<SetParametersResult> {
    let tab = table.lock().map(|v| v.clone()).unwrap_or_default();
    let checked: Vec<Result<f64, String>> = req
        .parameter
        .iter()
        .map(|p| requested(&tab, &p.name, &p.value))
        .collect();
    let refuse_all = atomic && checked.iter().any(Result::is_err);
    let to_send: Vec<(String, f64)> = req
        .parameter
        .iter()
        .zip(&checked)
        .filter_map(|(p, c)| c.as_ref().ok().map(|v| (p.name.clone(), *v)))
        .collect();
    let mut from_loop = Vec::new();
    if !refuse_all && !to_send.is_empty() {
        let (ack, done) = tokio::sync::oneshot::channel();
        if to_loop.send((to_send.clone(), atomic, ack)).is_ok() {
            from_loop = tokio::time::timeout(std::time::Duration::from_secs(2), done)
                .await
                .ok()
                .and_then(Result::ok)
                .unwrap_or_default();
        }
    }
    let mut verdicts = from_loop.into_iter();
    let results: Vec<SetParametersResult> = checked
        .iter()
        .map(|c| {
            let r = match c {
                Err(e) => Err(e.clone()),
                Ok(_) if refuse_all => {
                    Err("not set: another parameter of this atomic set was refused".into())
                }
                Ok(_) => verdicts
                    .next()
                    .unwrap_or_else(|| Err("the loop did not answer".into())),
            };
            SetParametersResult {
                successful: r.is_ok(),
                reason: r.err().unwrap_or_default(),
            }
        })
        .collect();
    let mut changed = Vec::new();
    if let Ok(mut t) = table.lock() {
        for ((name, value), r) in to_send.iter().zip(
            results
                .iter()
                .zip(&checked)
                .filter(|(_, c)| c.is_ok())
                .map(|(r, _)| r),
        ) {
            if r.successful {
                if let Some(p) = t.iter_mut().find(|p| p.name == *name) {
                    p.value = *value;
                    changed.push(Parameter {
                        name: p.name.clone(),
                        value: value_of(p),
                    });
                }
            }
        }
    }
    if !changed.is_empty() {
        let (to_publish, node) = &**events;
        let event = ParameterEvent {
            stamp: ros2_client::builtin_interfaces::Time::now(),
            node: node.clone(),
            new_parameters: Vec::new(),
            changed_parameters: changed,
            deleted_parameters: Vec::new(),
        };
        let _ = to_publish.send(event);
    }
    results
}

/// Where the changes go to be published on `/parameter_events` (in order, after the
/// startup event), and the node's full name that its events carry.
type Events = Arc<(tokio::sync::mpsc::UnboundedSender<ParameterEvent>, String)>;
