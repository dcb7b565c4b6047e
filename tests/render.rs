//! `palpate render` (issue 16, item 5): a recorded frame as a PNG, checked by its
//! pixels: the displacement colours, the tool, the force arrow.

mod common;
use common::*;

fn pixels(path: &std::path::Path) -> image::RgbImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8()
}

/// Pixels within 6 of `c` in every channel.
fn count(img: &image::RgbImage, c: [u8; 3]) -> usize {
    img.pixels()
        .filter(|p| (0..3).all(|i| (p.0[i] as i32 - c[i] as i32).abs() <= 6))
        .count()
}

#[test]
fn render_draws_the_pressed_tissue_the_tool_and_the_force() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("indent.mcap");
    let o = palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/box_indent.yaml",
        "--steps",
        "1200",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (late, early) = (dir.path().join("late.png"), dir.path().join("early.png"));
    let o = palpate(&[
        "render",
        rec.to_str().unwrap(),
        "--out",
        late.to_str().unwrap(),
        "--size",
        "900x600",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["arrows"], 1, "{r}");
    assert!(r["contact_points"].as_u64().unwrap() > 0, "{r}");
    // Tick 17, before the ball reaches the block (it starts 2 mm above).
    let o = palpate(&[
        "render",
        rec.to_str().unwrap(),
        "--tick",
        "17",
        "--out",
        early.to_str().unwrap(),
        "--size",
        "900x600",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (late, early) = (pixels(&late), pixels(&early));
    assert_eq!(late.dimensions(), (900, 600));
    assert_eq!(late.get_pixel(0, 0).0, [255, 255, 255], "white background");
    // The force arrow's colour (1.0, 0.8, 0.1) while pressing, none before.
    let arrow = [255, 204, 26];
    assert!(count(&late, arrow) > 50, "no arrow drawn");
    assert_eq!(count(&early, arrow), 0, "an arrow before contact");
    // Displacement colours: viridis turns from purple (green below red) to teal and
    // green (green above red) with the displacement; only the pressed frame has them.
    let teal = |img: &image::RgbImage| {
        img.pixels()
            .filter(|p| p.0[1] as i32 > p.0[0] as i32 + 30)
            .count()
    };
    assert!(
        teal(&late) > teal(&early) + 100,
        "pressed {} against rest {}",
        teal(&late),
        teal(&early)
    );
    // The tool's grey (0.75, 0.77, 0.8) shaded: neutral pixels, slightly blue.
    let grey = |img: &image::RgbImage| {
        img.pixels()
            .filter(|p| {
                let [r, g, b] = p.0;
                b > 60 && b < 250 && b > r && b - r <= 16 && g >= r && (g as i32 - r as i32) <= 8
            })
            .count()
    };
    assert!(grey(&late) > 500, "the ball is not drawn ({})", grey(&late));
}

#[test]
fn render_refuses_what_it_cannot_draw_with_a_reason() {
    let dir = tempfile::tempdir().unwrap();
    let lean = dir.path().join("lean.mcap");
    let o = palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/box_demo.yaml",
        "--steps",
        "40",
        "--record",
        lean.to_str().unwrap(),
        "--no-viewer-topics",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let png = dir.path().join("x.png");
    for (args, says) in [
        (
            vec![
                "render",
                lean.to_str().unwrap(),
                "--out",
                png.to_str().unwrap(),
            ],
            "no viewer topics",
        ),
        (
            vec![
                "render",
                lean.to_str().unwrap(),
                "--out",
                png.to_str().unwrap(),
                "--size",
                "10x10",
            ],
            "--size 10x10",
        ),
    ] {
        let o = palpate(&args);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{e}");
        assert!(e.contains(says), "{e}");
        assert!(!e.contains("panicked"), "{e}");
    }
}
