//! A session: one scene stepped tick by tick, its outputs as ROS 2 messages, and every
//! decision that depends on the outside world made explicit as an [`Event`].
//!
//! The live loop (`palpate serve`) decides from wall-clock facts (which poses have
//! arrived by this tick, how long a tool has been silent, a service call) and hands
//! the decisions to [`Session::apply`]; everything after that is a deterministic
//! function of the scene and the events. A recording keeps the events with their
//! ticks, so `palpate replay --verify` runs the same code on the same events and must
//! produce the same bytes. Headless runs (`simulate`) have no events at all.
//!
//! Ticks count from 1: an event recorded with tick `t` is applied just before the
//! `t`-th step, and that step's outputs carry `t`.
//!
//! **What viewers draw** (Foxglove's 3D panel, RViz; no plugin): [`Session::marker`]
//! is the deformed surface as a `TRIANGLE_LIST` in frame `world`, each corner
//! coloured by its node's displacement from rest (the viridis map, saturating at
//! [`DISPLACEMENT_COLOUR_FRACTION`] of the mesh's smallest extent);
//! [`Session::tool_markers`] draws, per tool, its shape (a `TRIANGLE_LIST` at its
//! pose, ns `tools`), where it touches the surface (`SPHERE_LIST`, a point per touching
//! surface triangle, ns `contacts`) and
//! the force of the tissue on it (`ARROW` from the tool's origin,
//! [`FORCE_ARROW_M_PER_N`] metres per newton, ns `forces`), a retracted tool's,
//! an empty list's and a zero force's marker sent as `DELETE`; [`Session::tf`] is
//! each active tool's frame (named as the tool) in `world`, for `/tf`, and for a
//! coupled tool holding a device pose the device's frame too (`<tool>_device`), so
//! a viewer shows where the hand is beside where the tissue stopped the tool.
//!
//! ## A coupled tool ([`crate::haptic::coupling`])
//! A streamed tool is coupled unless its scene says otherwise. Its poses are the
//! device's; each tick, before the step, the simulated tool moves under the
//! coupling and the tissue's force of the last step, and the tissue's step sees the
//! simulated tool's pose; after the step the device is sent the coupling's force
//! ([`Session::wrench`]), not the tissue's. All of it is a function of the events,
//! so it replays bit for bit. [`Session::coupling_state`] reports each coupling
//! (device and simulated tool poses, offset, output before and after its limits,
//! passivity margins) at the mesh rate.

use crate::contact::pose::validate_pose;
use crate::haptic::coupling::{Coupling, Gains};
use crate::haptic::local::LocalModel;
use crate::mesh::Vec3;
use crate::msgs::{
    Clock, ColorRGBA, ContactState, CouplingState, DeformedMesh, Header, LoopEvent, Marker,
    MarkerArray, MeshTopology, Point, Pose, PoseStamped, Quaternion, TfMessage, Time, ToolContact,
    ToolCoupling, Transform, TransformStamped, Vector3, Wrench, WrenchStamped,
};
use crate::scene::Scenario;

pub mod params;

/// The surface marker's colour saturates at this fraction of the mesh's smallest
/// bounding-box extent of displacement (4 mm on a 20 mm thick block).
pub const DISPLACEMENT_COLOUR_FRACTION: f64 = 0.2;
/// Length of a force arrow per newton (m/N): 0.167 N draws an 8 mm arrow.
pub const FORCE_ARROW_M_PER_N: f64 = 0.05;
/// A surface triangle within this distance of a tool (m) is drawn as touching it.
pub const TOUCH_TOLERANCE: f64 = 1e-5;

/// The viridis colour map at `t` in 0..=1 (five stops, linear between them).
pub fn viridis(t: f64) -> ColorRGBA {
    const STOPS: [[f32; 3]; 5] = [
        [0.267, 0.005, 0.329],
        [0.230, 0.322, 0.546],
        [0.128, 0.567, 0.551],
        [0.369, 0.789, 0.383],
        [0.993, 0.906, 0.144],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let s = t * (STOPS.len() - 1) as f64;
    let i = (s.floor() as usize).min(STOPS.len() - 2);
    let f = (s - i as f64) as f32;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    ColorRGBA {
        r: a[0] + f * (b[0] - a[0]),
        g: a[1] + f * (b[1] - a[1]),
        b: a[2] + f * (b[2] - a[2]),
        a: 1.0,
    }
}

fn point(v: Vec3) -> Point {
    Point {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn pose_msg(p: &nalgebra::Isometry3<f64>) -> Pose {
    let (t, q) = (p.translation.vector, p.rotation.coords);
    Pose {
        position: point(t),
        orientation: Quaternion {
            x: q[0],
            y: q[1],
            z: q[2],
            w: q[3],
        },
    }
}

/// One decision of the loop, applied before a step.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Tool `k` takes this pose (as received; validated again when applied).
    Pose(usize, PoseStamped),
    /// Tool `k` is retracted (its poses stopped).
    Retract(usize),
    /// The tissue returns to rest.
    Reset,
    /// The loop pauses (true) or resumes (false).
    Pause(bool),
    /// A parameter takes a new value ([`params`]; checked before the event is made).
    Param(String, f64),
}

/// Error of [`Event::from_msg`].
#[derive(Debug, thiserror::Error)]
pub enum EventError {
    /// The tool is not in the scene.
    #[error("tick {tick}: loop event names tool '{tool}', which the scene does not have")]
    UnknownTool {
        /// Tick.
        tick: u64,
        /// Name.
        tool: String,
    },
    /// An unknown kind.
    #[error("tick {tick}: loop event kind {kind} is not one of 0 to 5")]
    Kind {
        /// Tick.
        tick: u64,
        /// Kind.
        kind: u8,
    },
}

impl Event {
    /// The event as recorded at `tick`; `names` are the scene's tool names.
    pub fn to_msg(&self, tick: u64, names: &[String]) -> LoopEvent {
        let m = LoopEvent {
            tick,
            ..LoopEvent::default()
        };
        match self {
            Event::Pose(k, p) => LoopEvent {
                kind: LoopEvent::POSE,
                tool: names[*k].clone(),
                pose: p.clone(),
                ..m
            },
            Event::Retract(k) => LoopEvent {
                kind: LoopEvent::RETRACT,
                tool: names[*k].clone(),
                ..m
            },
            Event::Reset => LoopEvent {
                kind: LoopEvent::RESET,
                ..m
            },
            Event::Pause(true) => LoopEvent {
                kind: LoopEvent::PAUSE,
                ..m
            },
            Event::Pause(false) => LoopEvent {
                kind: LoopEvent::RESUME,
                ..m
            },
            Event::Param(name, value) => LoopEvent {
                kind: LoopEvent::PARAMETER,
                parameter: name.clone(),
                value: *value,
                ..m
            },
        }
    }

    /// The event of a recorded message.
    pub fn from_msg(m: &LoopEvent, names: &[String]) -> Result<Event, EventError> {
        let tool = || {
            names
                .iter()
                .position(|n| *n == m.tool)
                .ok_or_else(|| EventError::UnknownTool {
                    tick: m.tick,
                    tool: m.tool.clone(),
                })
        };
        Ok(match m.kind {
            LoopEvent::POSE => Event::Pose(tool()?, m.pose.clone()),
            LoopEvent::RETRACT => Event::Retract(tool()?),
            LoopEvent::RESET => Event::Reset,
            LoopEvent::PAUSE => Event::Pause(true),
            LoopEvent::RESUME => Event::Pause(false),
            LoopEvent::PARAMETER => Event::Param(m.parameter.clone(), m.value),
            kind => return Err(EventError::Kind { tick: m.tick, kind }),
        })
    }
}

/// The scene, the tick counter and the state the events change.
#[derive(Debug, Clone)]
pub struct Session {
    /// The scene.
    pub sc: Scenario,
    /// Ticks completed.
    pub tick: u64,
    /// Whether stepping is paused.
    pub paused: bool,
    /// Per tool: whether its poses are streamed (not scripted).
    pub streamed: Vec<bool>,
    /// Per streamed tool: the stamp of the pose it holds (echoed in its wrench).
    stamps: Vec<Time>,
    /// Tool names.
    pub names: Vec<String>,
    /// What the viewer markers need that never changes: each tool's triangles in
    /// its frame, the displacement of full colour (m).
    tool_triangles: Vec<Vec<[Vec3; 3]>>,
    colour_scale: f64,
    /// Per tool, its virtual coupling (coupled streamed tools).
    couplings: Vec<Option<Coupling>>,
}

impl Session {
    /// A session on `sc`: every tool without a trajectory takes its poses from
    /// outside (streamed) and starts retracted until its first pose.
    pub fn new(sc: Scenario) -> Session {
        let streamed: Vec<bool> = sc.trajectories.iter().map(|t| t.is_none()).collect();
        Session::with_streamed(sc, streamed)
    }

    /// A headless session (`simulate`): no tool is streamed; a tool without a
    /// trajectory stays where the scene puts it, in contact.
    pub fn headless(sc: Scenario) -> Session {
        let n = sc.sim.contact.tools.len();
        Session::with_streamed(sc, vec![false; n])
    }

    /// A session whose tool `k` is streamed when `streamed[k]` (as a recording says).
    pub fn with_streamed(mut sc: Scenario, streamed: Vec<bool>) -> Session {
        for (tool, s) in sc.sim.contact.tools.iter_mut().zip(&streamed) {
            if *s {
                tool.active = false;
            }
        }
        let names: Vec<String> = sc
            .sim
            .contact
            .tools
            .iter()
            .map(|t| t.name.clone())
            .collect();
        let n = streamed.len();
        let tool_triangles = sc
            .sim
            .contact
            .tools
            .iter()
            .map(|t| t.surface_triangles())
            .collect();
        let (lo, hi) = sc.sim.model.mesh.bounds();
        let extent = (hi - lo).min();
        let colour_scale = if extent.is_finite() && extent > 0.0 {
            DISPLACEMENT_COLOUR_FRACTION * extent
        } else {
            1.0
        };
        let dt = sc.sim.params.dt;
        let couplings = (0..n)
            .map(|k| {
                let spec = sc.couplings.get(k)?.as_ref().filter(|_| streamed[k])?;
                let radius = crate::scene::tool_radius(&sc.sim.contact.tools[k].shape);
                // The scene checked the spec at its own step; the loop's period
                // (positive, checked by the caller) only replaces the default
                // sample period, so this cannot fail where the scene loaded.
                match Gains::choose(spec, radius, dt) {
                    Ok(g) => Some(Coupling::new(g)),
                    Err(e) => {
                        tracing::error!(tool = %names[k], "coupling off: {e}");
                        None
                    }
                }
            })
            .collect();
        Session {
            sc,
            tick: 0,
            paused: false,
            streamed,
            stamps: vec![Time::default(); n],
            names,
            tool_triangles,
            colour_scale,
            couplings,
        }
    }

    /// Tool `k`'s coupling, if it is coupled.
    pub fn coupling(&self, k: usize) -> Option<&Coupling> {
        self.couplings.get(k)?.as_ref()
    }

    /// Per tool, whether it is coupled (as a recording's metadata keeps it).
    pub fn coupled(&self) -> Vec<bool> {
        self.couplings.iter().map(Option::is_some).collect()
    }

    /// Drops tool `k`'s coupling: its poses then move the tool directly and its
    /// wrench is the tissue's (direct rendering; a recording made before coupling).
    pub fn uncouple(&mut self, k: usize) {
        if let Some(c) = self.couplings.get_mut(k) {
            *c = None;
        }
    }

    /// Applies one event. A pose that fails validation is ignored (the node never
    /// hands one over; a corrupt recording may) and reported as `false`.
    pub fn apply(&mut self, e: &Event) -> bool {
        match e {
            Event::Pose(k, m) => {
                let (p, q) = (m.pose.position, m.pose.orientation);
                let Ok(pose) = validate_pose([p.x, p.y, p.z], [q.x, q.y, q.z, q.w]) else {
                    return false;
                };
                let tool = &mut self.sc.sim.contact.tools[*k];
                if let Some(c) = &mut self.couplings[*k] {
                    // The device's pose; the simulated tool follows it in `step`.
                    c.set_device(pose, self.sc.sim.params.dt);
                    if !tool.active {
                        tool.teleport(*c.tool_pose());
                        tool.active = true;
                    }
                } else if !tool.active {
                    tool.teleport(pose);
                    tool.active = true;
                } else {
                    tool.set_pose(pose);
                }
                self.stamps[*k] = m.header.stamp;
            }
            Event::Retract(k) => {
                self.sc.sim.contact.tools[*k].active = false;
                if let Some(c) = &mut self.couplings[*k] {
                    c.release();
                }
            }
            Event::Reset => self.sc.sim.reset(),
            Event::Pause(p) => self.paused = *p,
            Event::Param(name, value) => return params::set(self, name, *value).is_ok(),
        }
        true
    }

    /// Runs the next tick's step (none while paused) and counts the tick.
    pub fn step(&mut self) -> Option<crate::sim::StepInfo> {
        self.tick += 1;
        if self.paused {
            return None;
        }
        self.sc.drive_tools();
        let dt = self.sc.sim.params.dt;
        // Coupled tools: the simulated tool moves under its coupling and the
        // tissue's force of the last step; the step sees where it gets to.
        for (c, tool) in self
            .couplings
            .iter_mut()
            .zip(&mut self.sc.sim.contact.tools)
        {
            let Some(c) = c else { continue };
            if tool.active && c.has_device() {
                let fc = nalgebra::Vector3::from(tool.output.force);
                let tc = nalgebra::Vector3::from(tool.output.torque);
                tool.set_pose(c.advance(dt, fc, tc));
            }
        }
        let info = self.sc.sim.step();
        for (c, tool) in self.couplings.iter_mut().zip(&self.sc.sim.contact.tools) {
            let Some(c) = c else { continue };
            if tool.active && c.has_device() {
                c.render(dt);
            }
        }
        Some(info)
    }

    /// The wrench of tool `k` after the last step: for a coupled tool the
    /// coupling's saturated force and torque on the device, otherwise the tissue's
    /// low-passed force and torque (zero while retracted), stamped with the pose it
    /// answers (streamed tools) or the simulated time (scripted ones).
    pub fn wrench(&self, k: usize) -> WrenchStamped {
        let tool = &self.sc.sim.contact.tools[k];
        let (f, tq) = if let Some(c) = &self.couplings[k] {
            if tool.active && c.has_device() {
                (c.output.force, c.output.torque)
            } else {
                ([0.0; 3], [0.0; 3])
            }
        } else if tool.active {
            (tool.output.filtered_force, tool.output.filtered_torque)
        } else {
            ([0.0; 3], [0.0; 3])
        };
        let stamp = if self.streamed[k] {
            self.stamps[k]
        } else {
            Time::from_secs(self.sc.sim.state.time)
        };
        WrenchStamped {
            header: Header {
                stamp,
                frame_id: tool.name.clone(),
            },
            wrench: Wrench {
                force: f.into(),
                torque: tq.into(),
            },
        }
    }

    /// Tool `k`'s local linear model after the last step, for a haptic thread to
    /// answer poses from until the next ([`crate::haptic::local`]). Direct
    /// rendering's stiffness is capped at `k_max` (N/m).
    pub fn local_model(&self, k: usize, k_max: f64) -> LocalModel {
        let tool = &self.sc.sim.contact.tools[k];
        if let Some(c) = &self.couplings[k] {
            let (v, _) = c.tool_velocity();
            return LocalModel {
                active: tool.active && c.has_device(),
                coupled: true,
                origin: c.tool_pose().translation.vector,
                velocity: v,
                stiffness: c.gains.stiffness,
                damping: c.gains.damping,
                max_force: c.gains.max_force,
                ..Default::default()
            };
        }
        let f = nalgebra::Vector3::from(tool.output.filtered_force);
        let n = f.norm();
        let d = tool.output.depth;
        LocalModel {
            active: tool.active,
            coupled: false,
            origin: tool.pose().translation.vector,
            force: f,
            normal: if n > 0.0 { f / n } else { f * 0.0 },
            stiffness: if d > 0.0 {
                (1.5 * n / d).min(k_max)
            } else {
                0.0
            },
            max_force: f64::INFINITY,
            ..Default::default()
        }
    }

    /// The stamp of the last pose of streamed tool `k`.
    pub fn stamp(&self, k: usize) -> Time {
        self.stamps[k]
    }

    /// The simulated time.
    pub fn clock(&self) -> Clock {
        Clock {
            clock: Time::from_secs(self.sc.sim.state.time),
        }
    }

    fn header(&self) -> Header {
        Header {
            stamp: Time::from_secs(self.sc.sim.state.time),
            frame_id: "world".into(),
        }
    }

    /// The deformed node positions.
    pub fn mesh_state(&self) -> DeformedMesh {
        DeformedMesh {
            header: self.header(),
            tick: self.tick,
            positions: self
                .sc
                .sim
                .state
                .x
                .iter()
                .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
                .collect(),
        }
    }

    /// The deformed surface as a triangle-list marker (for RViz and Foxglove), each
    /// corner coloured by its node's displacement (see the module docs).
    pub fn marker(&self) -> Marker {
        let x = &self.sc.sim.state.x;
        let x0 = &self.sc.sim.model.mesh.nodes;
        let surface = &self.sc.sim.model.mesh.surface;
        Marker {
            header: self.header(),
            ns: "palpate".into(),
            id: 0,
            type_: Marker::TRIANGLE_LIST,
            action: Marker::ADD,
            scale: Vector3 {
                x: 1.0,
                y: 1.0,
                z: 1.0,
            },
            color: ColorRGBA {
                r: 0.85,
                g: 0.45,
                b: 0.45,
                a: 1.0,
            },
            points: surface
                .iter()
                .flatten()
                .map(|&v| point(x[v as usize]))
                .collect(),
            colors: surface
                .iter()
                .flatten()
                .map(|&v| viridis((x[v as usize] - x0[v as usize]).norm() / self.colour_scale))
                .collect(),
            ..Default::default()
        }
    }

    /// Per tool: its shape, the surface nodes touching it and the force of the
    /// tissue on it, as markers (see the module docs). Marker `id` is the tool's index.
    pub fn tool_markers(&self) -> MarkerArray {
        let x = &self.sc.sim.state.x;
        let surface = &self.sc.sim.model.mesh.surface;
        let mut touching = Vec::new();
        let mut markers = Vec::with_capacity(3 * self.names.len());
        for (k, tool) in self.sc.sim.contact.tools.iter().enumerate() {
            let pose = tool.pose();
            let base = |ns: &str, type_: i32, show: bool| Marker {
                header: self.header(),
                ns: ns.into(),
                id: k as i32,
                type_,
                action: if show { Marker::ADD } else { Marker::DELETE },
                ..Default::default()
            };
            markers.push(Marker {
                pose: pose_msg(pose),
                scale: Vector3 {
                    x: 1.0,
                    y: 1.0,
                    z: 1.0,
                },
                color: ColorRGBA {
                    r: 0.75,
                    g: 0.77,
                    b: 0.8,
                    a: 1.0,
                },
                points: self.tool_triangles[k]
                    .iter()
                    .flatten()
                    .map(|&v| point(v))
                    .collect(),
                ..base("tools", Marker::TRIANGLE_LIST, tool.active)
            });
            tool.contact_points(x, surface, TOUCH_TOLERANCE, &mut touching);
            markers.push(Marker {
                pose: Pose::default(),
                scale: Vector3 {
                    x: 0.001,
                    y: 0.001,
                    z: 0.001,
                },
                color: ColorRGBA {
                    r: 0.9,
                    g: 0.1,
                    b: 0.1,
                    a: 1.0,
                },
                points: touching.iter().map(|&p| point(p)).collect(),
                ..base("contacts", Marker::SPHERE_LIST, !touching.is_empty())
            });
            let f = Vec3::from(tool.output.force);
            let from = pose.translation.vector;
            let shown = tool.active && f.norm() > 0.0 && f.norm().is_finite();
            markers.push(Marker {
                pose: Pose::default(),
                // An arrow given by two points: shaft diameter, head diameter, head length.
                scale: Vector3 {
                    x: 0.001,
                    y: 0.002,
                    z: 0.002,
                },
                color: ColorRGBA {
                    r: 1.0,
                    g: 0.8,
                    b: 0.1,
                    a: 1.0,
                },
                points: if shown {
                    vec![point(from), point(from + FORCE_ARROW_M_PER_N * f)]
                } else {
                    Vec::new()
                },
                ..base("forces", Marker::ARROW, shown)
            });
        }
        MarkerArray { markers }
    }

    /// Each active tool's frame (named as the tool) in `world`, and after it, for a
    /// coupled tool holding a device pose, the device's frame (`<tool>_device`), for
    /// `/tf`.
    pub fn tf(&self) -> TfMessage {
        let frame = |child: String, p: &nalgebra::Isometry3<f64>| {
            let p = pose_msg(p);
            TransformStamped {
                header: self.header(),
                child_frame_id: child,
                transform: Transform {
                    translation: Vector3 {
                        x: p.position.x,
                        y: p.position.y,
                        z: p.position.z,
                    },
                    rotation: p.orientation,
                },
            }
        };
        let mut transforms = Vec::new();
        for (t, c) in self.sc.sim.contact.tools.iter().zip(&self.couplings) {
            if !t.active {
                continue;
            }
            transforms.push(frame(t.name.clone(), t.pose()));
            if let Some(c) = c.as_ref().filter(|c| c.has_device()) {
                transforms.push(frame(format!("{}_device", t.name), c.device_pose()));
            }
        }
        TfMessage { transforms }
    }

    /// Whether any tool is coupled (then [`Session::coupling_state`] has something
    /// to say).
    pub fn any_coupled(&self) -> bool {
        self.couplings.iter().any(Option::is_some)
    }

    /// The state of every coupled tool's virtual coupling after the last tick.
    pub fn coupling_state(&self) -> CouplingState {
        let tools = self
            .couplings
            .iter()
            .zip(&self.names)
            .filter_map(|(c, name)| {
                let c = c.as_ref()?;
                let o = &c.output;
                Some(ToolCoupling {
                    name: name.clone(),
                    has_device: c.has_device(),
                    device_pose: pose_msg(c.device_pose()),
                    tool_pose: pose_msg(c.tool_pose()),
                    offset: o.offset.into(),
                    angle: o.angle,
                    force: o.force.into(),
                    torque: o.torque.into(),
                    raw_force: o.raw_force.into(),
                    saturated: o.saturated,
                    saturated_ticks: c.saturated_ticks,
                    stiffness: c.gains.stiffness,
                    damping: c.gains.damping,
                    passivity_margin: c.gains.passivity_margin(),
                    angular_passivity_margin: c.gains.angular_passivity_margin(),
                })
            })
            .collect();
        CouplingState {
            header: self.header(),
            tick: self.tick,
            tools,
        }
    }

    /// Each tool's contact summary.
    pub fn contacts(&self) -> ContactState {
        ContactState {
            header: self.header(),
            tick: self.tick,
            tools: self
                .sc
                .sim
                .contact
                .tools
                .iter()
                .map(|t| ToolContact {
                    name: t.name.clone(),
                    active: t.active,
                    contact_points: t.output.contact_points as u32,
                    depth: t.output.depth,
                    force: t.output.force.into(),
                    torque: t.output.torque.into(),
                    max_force: t.counters.max_force,
                })
                .collect(),
        }
    }

    /// The mesh's connectivity and rest positions (published once, latched).
    pub fn topology(&self) -> MeshTopology {
        let m = &self.sc.sim.model.mesh;
        MeshTopology {
            header: Header {
                stamp: Time::default(),
                frame_id: "world".into(),
            },
            node_count: m.nodes.len() as u32,
            surface_triangles: m.surface.iter().flatten().copied().collect(),
            tetrahedra: m.tets.iter().flatten().copied().collect(),
            rest_positions: m
                .nodes
                .iter()
                .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
                .collect(),
        }
    }
}
