//! `palpate render FILE.mcap --out F.png`: one frame of a recording as a picture,
//! drawn from the topics a viewer draws (see [`crate::session`]): the surface
//! marker coloured by displacement, the tools' shapes, where they touch the surface
//! and the force arrows, at one recorded tick.
//!
//! A small software renderer, so that it needs no GPU and no viewer: an orthographic
//! camera looking at the scene from `azimuth` (about the vertical `z`, from `+x`) and
//! `elevation`; the triangles that face the camera (the surface and the tool
//! meshes are closed and outward oriented) lit by one directional light
//! (`0.3 + 0.7 max(0, n . l)` of their colour), drawn far to near (the painter's
//! algorithm), then the contact points and the force arrows on top, a caption and a
//! colour bar. Written as PNG through plotters' bitmap backend.

use crate::msgs::schema::from_cdr;
use crate::msgs::{ColorRGBA, Marker, MarkerArray, MeshTopology, Point};
use crate::record::read::{read_file, Contents};
use crate::record::{self, Topic, METADATA_NAME};
use crate::session::{viridis, DISPLACEMENT_COLOUR_FRACTION};
use anyhow::{bail, Context};
use nalgebra::{UnitQuaternion, Vector3};
use plotters::prelude::*;
use std::path::Path;

/// How to draw.
#[derive(Debug, Clone)]
pub struct RenderOptions {
    /// The recorded tick to draw (None: the last one with a surface marker).
    pub tick: Option<u64>,
    /// Picture size (pixels).
    pub width: u32,
    /// Picture size (pixels).
    pub height: u32,
    /// Camera azimuth about `z`, degrees from `+x`.
    pub azimuth_deg: f64,
    /// Camera elevation above the `x`-`y` plane, degrees.
    pub elevation_deg: f64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            tick: None,
            width: 1200,
            height: 800,
            azimuth_deg: -60.0,
            elevation_deg: 30.0,
        }
    }
}

/// What was drawn.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RenderReport {
    /// The tick drawn.
    pub tick: u64,
    /// Its simulated time (s).
    pub time_s: f64,
    /// Triangles drawn (facing the camera).
    pub triangles: usize,
    /// Contact points drawn.
    pub contact_points: usize,
    /// Force arrows drawn.
    pub arrows: usize,
    /// The displacement of full colour (m).
    pub colour_scale_m: f64,
}

type V3 = Vector3<f64>;

fn v(p: &Point) -> V3 {
    V3::new(p.x, p.y, p.z)
}

fn rgb(c: &ColorRGBA, shade: f64) -> RGBColor {
    let f = |x: f32| ((x as f64 * shade).clamp(0.0, 1.0) * 255.0).round() as u8;
    RGBColor(f(c.r), f(c.g), f(c.b))
}

/// The message of `topic` recorded at `tick` (its MCAP sequence).
fn at<T: serde::de::DeserializeOwned>(
    c: &Contents,
    topic: &str,
    tick: u64,
) -> anyhow::Result<Option<T>> {
    let Some(id) = c.channel_id(topic) else {
        return Ok(None);
    };
    match c
        .messages
        .iter()
        .find(|m| m.channel == id && m.sequence as u64 == tick)
    {
        Some(m) => Ok(Some(from_cdr(&m.data).with_context(|| {
            format!("{topic} at tick {tick}: the message does not decode")
        })?)),
        None => Ok(None),
    }
}

/// Draws one tick of the recording at `path` into the PNG file `out`.
pub fn render(path: &Path, out: &Path, opt: &RenderOptions) -> anyhow::Result<RenderReport> {
    let pstr = path.display().to_string();
    if opt.width < 200 || opt.height < 150 || opt.width > 8000 || opt.height > 8000 {
        bail!(
            "--size {}x{}: each side from 200x150 to 8000x8000 pixels",
            opt.width,
            opt.height
        );
    }
    let c = read_file(path)?;
    let meta = c
        .metadata(METADATA_NAME)
        .with_context(|| format!("{pstr}: no 'palpate' metadata: not a Palpate recording"))?;
    let (ns, names) = record::recorded_topics(meta);
    let scene = meta.get("scene_name").cloned().unwrap_or_default();
    let marker_topic = record::topic_name(&ns, &names, Topic::Marker);
    let Some(mid) = c.channel_id(&marker_topic) else {
        bail!("{pstr}: no {marker_topic}: the recording has no viewer topics (recorded with --no-viewer-topics?), which render draws");
    };
    let ticks: Vec<u64> = c
        .messages
        .iter()
        .filter(|m| m.channel == mid)
        .map(|m| m.sequence as u64)
        .collect();
    let (Some(&first), Some(&last)) = (ticks.iter().min(), ticks.iter().max()) else {
        bail!("{pstr}: {marker_topic} holds no message: nothing to draw");
    };
    let tick = opt.tick.unwrap_or(last);
    let surface: Marker = at(&c, &marker_topic, tick)?.with_context(|| {
        format!(
            "{pstr}: --tick {tick}: no surface marker at that tick (recorded every {} ticks from {first} to {last})",
            meta.get("mesh_every").map(String::as_str).unwrap_or("?")
        )
    })?;
    let tools: MarkerArray = at(
        &c,
        &record::topic_name(&ns, &names, Topic::ToolMarkers),
        tick,
    )?
    .unwrap_or_default();
    let topo: Option<MeshTopology> = at(&c, &record::topic_name(&ns, &names, Topic::Topology), 0)?;
    let colour_scale = topo
        .map(|t| {
            let p: Vec<V3> = t
                .rest_positions
                .chunks_exact(3)
                .map(|q| V3::new(q[0] as f64, q[1] as f64, q[2] as f64))
                .collect();
            let lo = p.iter().fold(V3::repeat(f64::INFINITY), |a, b| a.inf(b));
            let hi = p
                .iter()
                .fold(V3::repeat(f64::NEG_INFINITY), |a, b| a.sup(b));
            DISPLACEMENT_COLOUR_FRACTION * (hi - lo).min()
        })
        .unwrap_or(f64::NAN);

    // The camera.
    let (a, e) = (opt.azimuth_deg.to_radians(), opt.elevation_deg.to_radians());
    let to_cam = V3::new(e.cos() * a.cos(), e.cos() * a.sin(), e.sin());
    let right = V3::z().cross(&to_cam).normalize();
    let up = to_cam.cross(&right);
    let light = (to_cam + 0.6 * up - 0.4 * right).normalize();

    // Triangles in world coordinates with their colour.
    let mut tris: Vec<([V3; 3], ColorRGBA)> = Vec::new();
    // Each triangle's colour: the mean of its corners' (or the marker's own colour
    // when the corners have none).
    let per_corner = surface.colors.len() == surface.points.len();
    for (k, t) in surface.points.chunks_exact(3).enumerate() {
        let col = if per_corner {
            let cs = &surface.colors[3 * k..3 * k + 3];
            ColorRGBA {
                r: (cs[0].r + cs[1].r + cs[2].r) / 3.0,
                g: (cs[0].g + cs[1].g + cs[2].g) / 3.0,
                b: (cs[0].b + cs[1].b + cs[2].b) / 3.0,
                a: 1.0,
            }
        } else {
            surface.color
        };
        tris.push(([v(&t[0]), v(&t[1]), v(&t[2])], col));
    }
    let mut points: Vec<(V3, ColorRGBA)> = Vec::new();
    let mut arrows: Vec<([V3; 2], ColorRGBA)> = Vec::new();
    for m in tools.markers.iter().filter(|m| m.action == Marker::ADD) {
        match (m.ns.as_str(), m.type_) {
            ("tools", Marker::TRIANGLE_LIST) => {
                let q = m.pose.orientation;
                let rot =
                    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
                let o = v(&m.pose.position);
                for t in m.points.chunks_exact(3) {
                    tris.push(([0, 1, 2].map(|i| o + rot * v(&t[i])), m.color));
                }
            }
            ("contacts", Marker::SPHERE_LIST) => {
                points.extend(m.points.iter().map(|p| (v(p), m.color)))
            }
            ("forces", Marker::ARROW) if m.points.len() == 2 => {
                arrows.push(([v(&m.points[0]), v(&m.points[1])], m.color))
            }
            _ => {}
        }
    }

    // Fit the picture: the screen bounds of everything drawn.
    let proj = |p: &V3| (p.dot(&right), p.dot(&up));
    let all = tris
        .iter()
        .flat_map(|(t, _)| t.iter())
        .chain(arrows.iter().flat_map(|(a, _)| a.iter()))
        .map(proj);
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !(x1 > x0 && y1 > y0) {
        bail!("{pstr}: tick {tick}: the surface marker spans no area; nothing to draw");
    }
    let (w, h) = (opt.width as f64, opt.height as f64);
    let (top, bottom, margin) = (60.0, 70.0, 30.0);
    let s = ((w - 2.0 * margin) / (x1 - x0)).min((h - top - bottom) / (y1 - y0));
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let px = |p: &V3| -> (i32, i32) {
        let (x, y) = proj(p);
        (
            (0.5 * w + s * (x - cx)).round() as i32,
            (top + 0.5 * (h - top - bottom) - s * (y - cy)).round() as i32,
        )
    };

    // Far to near, facing the camera only.
    let mut faces: Vec<(f64, [V3; 3], ColorRGBA, f64)> = tris
        .iter()
        .filter_map(|(t, col)| {
            let n = (t[1] - t[0]).cross(&(t[2] - t[0]));
            let len = n.norm();
            if len.is_nan() || len <= 0.0 {
                return None;
            }
            let n = n / len;
            (n.dot(&to_cam) > 0.0).then(|| {
                let depth = (t[0] + t[1] + t[2]).dot(&to_cam) / 3.0;
                (depth, *t, *col, 0.3 + 0.7 * n.dot(&light).max(0.0))
            })
        })
        .collect();
    faces.sort_by(|a, b| a.0.total_cmp(&b.0));

    let draw_err = |e: &dyn std::fmt::Display| anyhow::anyhow!("{}: drawing: {e}", out.display());
    let root = BitMapBackend::new(out, (opt.width, opt.height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(&e))?;
    for (_, t, col, shade) in &faces {
        let c = rgb(col, *shade);
        root.draw(&Polygon::new(t.map(|p| px(&p)).to_vec(), c.filled()))
            .map_err(|e| draw_err(&e))?;
    }
    for (p, col) in &points {
        root.draw(&Circle::new(px(p), 4, rgb(col, 1.0).filled()))
            .map_err(|e| draw_err(&e))?;
    }
    for ([a, b], col) in &arrows {
        let (pa, pb) = (px(a), px(b));
        let style = ShapeStyle {
            color: rgb(col, 1.0).to_rgba(),
            filled: true,
            stroke_width: 5,
        };
        root.draw(&PathElement::new(vec![pa, pb], style))
            .map_err(|e| draw_err(&e))?;
        // The head: two strokes back from the tip at 25 degrees.
        let d = ((pb.0 - pa.0) as f64, (pb.1 - pa.1) as f64);
        let len = (d.0 * d.0 + d.1 * d.1).sqrt();
        if len > 1.0 {
            let (ux, uy) = (d.0 / len, d.1 / len);
            let head = (0.3 * len).clamp(8.0, 30.0);
            for sgn in [-1.0f64, 1.0] {
                let (c, sn) = (25f64.to_radians().cos(), sgn * 25f64.to_radians().sin());
                let (hx, hy) = (ux * c - uy * sn, ux * sn + uy * c);
                let q = (
                    pb.0 - (head * hx).round() as i32,
                    pb.1 - (head * hy).round() as i32,
                );
                root.draw(&PathElement::new(vec![pb, q], style))
                    .map_err(|e| draw_err(&e))?;
            }
        }
    }
    // Caption and colour bar.
    let time = surface.header.stamp.secs();
    let force: Vec<String> = arrows
        .iter()
        .map(|([a, b], _)| {
            format!(
                "{:.3} N",
                (b - a).norm() / crate::session::FORCE_ARROW_M_PER_N
            )
        })
        .collect();
    let caption = format!(
        "{scene}: tick {tick}, t = {time:.3} s; force of the tissue on the tool{}{}",
        if force.is_empty() { ": none" } else { " " },
        force.join(", ")
    );
    let font = ("sans-serif", 22).into_font().color(&BLACK);
    root.draw(&Text::new(caption, (20, 18), font.clone()))
        .map_err(|e| draw_err(&e))?;
    let (bx, by, bw) = (20, opt.height as i32 - 45, 300);
    for i in 0..bw {
        let c = rgb(&viridis(i as f64 / (bw - 1) as f64), 1.0);
        root.draw(&Rectangle::new(
            [(bx + i, by), (bx + i + 1, by + 18)],
            c.filled(),
        ))
        .map_err(|e| draw_err(&e))?;
    }
    let small = ("sans-serif", 18).into_font().color(&BLACK);
    root.draw(&Text::new(
        format!(
            "displacement 0 to {:.1} mm (and beyond); arrow {:.0} mm per N",
            colour_scale * 1e3,
            crate::session::FORCE_ARROW_M_PER_N * 1e3
        ),
        (bx + bw + 15, by),
        small,
    ))
    .map_err(|e| draw_err(&e))?;
    root.present().map_err(|e| draw_err(&e))?;
    Ok(RenderReport {
        tick,
        time_s: time,
        triangles: faces.len(),
        contact_points: points.len(),
        arrows: arrows.len(),
        colour_scale_m: colour_scale,
    })
}
