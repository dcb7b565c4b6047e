//! `palpate bench`: runs a part of the harness ([`palpate::bench`]) and prints its
//! table; the CSV files and plots go to the output folder.

use anyhow::Context;
use std::io::IsTerminal;
use std::path::PathBuf;

/// The arguments of `palpate bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// soak (the server on box_8_probes for --minutes, eight probes streamed at 1 kHz by independent Cyclone DDS peers from Python's cyclonedds package, services called, a subscriber coming and going, recording on: memory and misses per minute, then the recording verified by replay), haptic (direct rendering against virtual coupling: a simulated hand and device, delays 0 to 5 ms), latency (pose to wrench over DDS on loopback: a bare echo, the loop, the loop stepping on each pose, the haptic thread at 1 and 4 kHz, with the server's stages), accuracy (with the model error), model (the model error alone: every material and integrator against linear FEM and converged Neo-Hookean), press (the ball's force against depth on refined meshes: mesh against model), stability, speed or record
    pub kind: String,
    /// Output folder for CSV and plots.
    #[arg(long, default_value = "bench-out")]
    pub out: PathBuf,
    /// One small point of each (checks the harness; seconds).
    #[arg(long)]
    pub quick: bool,
    /// `model` and `accuracy`: run only this case of the model error (block_six,
    /// block_five, block_gmsh, block_press, block_compress, organ_sag, organ_press,
    /// cantilever;
    /// repeatable).
    #[arg(long = "case")]
    pub cases: Vec<String>,
    /// `press`: also the meshes up to this many times finer than the bundled one
    /// (1 to 3; each finer reference takes minutes a depth).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=3))]
    pub refine: u32,
    /// `soak`: how long the server runs under its peers (minutes; with --quick
    /// half a minute).
    #[arg(long, default_value_t = 60.0)]
    pub minutes: f64,
}

/// Runs the harness `a.kind` (`palpate bench --help`), writing into `a.out`.
pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    let BenchArgs {
        kind,
        out,
        quick,
        cases,
        refine,
        minutes,
    } = a;
    let (kind, out, cases) = (kind.as_str(), out.as_path(), cases.as_slice());
    use palpate::bench::{accuracy, speed, stability};
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = if root.join("launch_configs").exists() {
        root.to_path_buf()
    } else {
        std::env::current_dir()?
    };
    let bar = |n: u64| {
        let b = indicatif::ProgressBar::new(n);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {elapsed_precise} {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        if !std::io::stderr().is_terminal() {
            b.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        }
        b
    };
    match kind {
        "accuracy" => {
            let plan = if quick {
                accuracy::Plan::quick()
            } else {
                accuracy::Plan::full()
            };
            let n: usize = plan.scenes.iter().map(|s| s.2.len() + 1).sum();
            let b = bar(n as u64);
            let rows = accuracy::run_plan(&root, out, &plan, &b)?;
            b.finish_and_clear();
            outln!(
                "{:<11} {:<24} {:>7} {:>12} {:>10} {:>10} {:>12} {:>12} {:>12}",
                "scene",
                "setting",
                "stable",
                "wall/sim s",
                "step ms",
                "disp err",
                "force err",
                "quantity",
                "analytic"
            );
            // A value with nothing behind it (no force yet, no analytic
            // solution for the scene: NaN) shows as "-".
            let err = |v: f64| {
                if v.is_nan() {
                    "-".to_string()
                } else {
                    format!("{v:.2e}")
                }
            };
            let num = |v: f64| {
                if v.is_nan() {
                    "-".to_string()
                } else {
                    format!("{v:.4e}")
                }
            };
            for r in &rows {
                outln!("{:<11} {:<24} {:>7} {:>12.4} {:>10.4} {:>10} {:>12} {:>12} {:>12}", r.scene, r.setting, r.stable, r.wall_per_sim_s, r.step_ms, err(r.disp_err), err(r.force_err), num(r.quantity), num(r.analytic));
            }
            if quick {
                let runs: Vec<String> = plan
                    .scenes
                    .iter()
                    .map(|s| format!("{} {} s", s.0, s.1))
                    .collect();
                outln!("quick mode: a short run of each scene ({}) at one setting beside a short reference. It checks that the harness runs and writes its files; it measures no accuracy (an error shows \"-\" where there is nothing to compare yet, such as a tool that has not reached the tissue). Leave out --quick for the measurements.", runs.join(", "));
            }
            for scene in ["box_indent", "box20k_indent", "seed_probe"] {
                if quick {
                    break;
                }
                let best = rows
                    .iter()
                    .filter(|r| {
                        r.scene == scene
                            && r.stable
                            && !r.setting.starts_with("reference")
                            && r.force_err <= 0.05
                    })
                    .min_by(|a, b| a.step_ms.total_cmp(&b.step_ms));
                match best {
                    Some(r) => outln!("fastest setting within 5 % tool-force error on {scene}: {} ({:.3} ms per step, force error {:.2} %)", r.setting, r.step_ms, 100.0 * r.force_err),
                    None => outln!("no setting of {scene} came within 5 % tool-force error"),
                }
            }
            let cal = accuracy::calibration(&root, out, if quick { 0.05 } else { 0.6 })?;
            for (l, m, f, e) in cal {
                outln!("cantilever tip deflection, {l} springs: {m:.4e} m; FEM {f:.4e} m ({:+.1} %); Euler-Bernoulli {e:.4e} m ({:+.1} %)", 100.0 * (m / f - 1.0), 100.0 * (m / e - 1.0));
            }
            model_error_table(
                &root,
                out,
                quick,
                cases,
                bar(palpate::bench::model_error::count(quick, cases) as u64),
            )?;
        }
        "model" => {
            model_error_table(
                &root,
                out,
                quick,
                cases,
                bar(palpate::bench::model_error::count(quick, cases) as u64),
            )?;
        }
        "stability" => {
            let g = if quick {
                stability::Grid::quick()
            } else {
                stability::Grid::full()
            };
            let b = bar(g.len() as u64);
            let cells = stability::run_grid(out, &g, &b)?;
            b.finish_and_clear();
            outln!("stable runs per time step {:?} (of {} scenarios; in brackets those held only by the limits)", g.dts, g.scenarios.len());
            for &setup in &g.setups {
                for &nu in &g.nus {
                    for constraints in [false, true] {
                        for &k in &g.stiffness {
                            let stable: Vec<String> = g
                                .dts
                                .iter()
                                .map(|&dt| {
                                    let (n, held) = stability::stable_at(
                                        &cells,
                                        (setup, nu, constraints, k, dt),
                                    );
                                    format!("{n}({held})")
                                })
                                .collect();
                            outln!(
                                "{setup:<30} nu {nu:<4} limits {:<3} stiffness x{k:<5}: {}",
                                if constraints { "on" } else { "off" },
                                stable.join(" ")
                            );
                        }
                    }
                }
            }
        }
        "speed" => {
            let sizes = if quick {
                vec![[4, 4, 5]]
            } else {
                speed::full_sizes()
            };
            let steps = if quick { 5 } else { 60 };
            // The common scene at the settings that matter, 1 and 2 threads.
            let n_set = speed::SETTINGS.len() * 4;
            let b = bar(if quick { n_set } else { n_set + 16 } as u64);
            let settings =
                speed::run_settings(&root, out, !quick, if quick { 5 } else { 200 }, &b)?;
            b.finish_and_clear();
            outln!(
                "{:>7} {:<11} {:<16} {:<6} {:>4} {:>4} {:>3} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8}",
                "tets",
                "material",
                "integrator",
                "ball",
                "sub",
                "iter",
                "thr",
                "ms/sim ms",
                "forces",
                "length",
                "bending",
                "contact",
                "other"
            );
            for r in &settings {
                use palpate::sim::Stage;
                let s = r.stages;
                let (forces, length, bending, contact) = (
                    s.forces(),
                    s.get(Stage::Length),
                    s.get(Stage::Bending),
                    s.get(Stage::Contact),
                );
                let other = r.step_ms - forces - length - bending - contact;
                outln!(
                    "{:>7} {:<11} {:<16} {:<6} {:>4} {:>4} {:>3} {:>9.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
                    r.tets, r.material, r.integrator, if r.ball { "5 mm" } else { "none" }, r.substeps, r.iterations, r.threads, r.step_ms, forces, length, bending, contact, other
                );
            }
            let b = bar((sizes.len()
                * (speed::VARIANTS.len() + speed::TWO_THREAD_VARIANTS.len()))
                as u64);
            let rows = speed::run_sizes(out, &sizes, steps, &b)?;
            b.finish_and_clear();
            // The stages that took time in some row, as columns (ms per step).
            let stages: Vec<_> = palpate::sim::Stage::ALL
                .into_iter()
                .filter(|&st| rows.iter().any(|r| r.stages.get(st) > 0.0))
                .collect();
            out!(
                "{:>7} {:<16} {:>3} {:>9} {:>14}",
                "tets", "variant", "thr", "ms/step", "tet-steps/s"
            );
            for st in &stages {
                out!(" {:>13}", st.name());
            }
            outln!("");
            for r in &rows {
                out!(
                    "{:>7} {:<16} {:>3} {:>9.3} {:>14.3e}",
                    r.tets, r.variant, r.threads, r.step_ms, r.tet_steps_per_s
                );
                for &st in &stages {
                    out!(" {:>13.3}", r.stages.get(st));
                }
                outln!("");
            }
        }
        "press" => {
            use palpate::bench::press;
            let b = bar(press::count(quick, refine) as u64);
            let rows = press::run_all(&root, out, quick, refine, &b)?;
            b.finish_and_clear();
            outln!("\nthe ball's press (press.csv): static linear FEM with the same contact on each mesh, the Neo-Hookean statics with it (bundled mesh, not --quick), Hertz, and Palpate's recommended setting (its last step's force, lateral over normal, and spread: standard deviation over mean in the last 50 ms)");
            outln!(
                "{:>8} {:>7} {:>8} {:>10} {:>10} {:>9} {:>10} {:>9} {:>9} {:>8}",
                "cell mm", "tets", "depth mm", "FEM+c N", "NH+c N", "Hertz N", "Palpate N", "lateral", "spread", "step ms"
            );
            for r in &rows {
                outln!(
                    "{:>8.2} {:>7} {:>8.1} {:>10.4} {:>10.4} {:>9.4} {:>10.4} {:>8.2}% {:>8.2}% {:>8.3}",
                    r.cell * 1e3,
                    r.tets,
                    r.depth * 1e3,
                    r.reference,
                    r.nonlinear,
                    r.hertz,
                    r.palpate,
                    100.0 * r.lateral,
                    100.0 * r.spread,
                    r.step_ms
                );
            }
        }
        "record" => {
            use palpate::bench::record;
            let scenes = [
                "launch_configs/scenes/box_demo.yaml",
                "launch_configs/scenes/box_indent.yaml",
            ];
            let (ticks, reps) = if quick { (50, 1) } else { (2000, 3) };
            let b = bar((scenes.len() * reps * 2) as u64);
            let rows = record::run(&root, out, &scenes, ticks, reps, &b)?;
            b.finish_and_clear();
            outln!(
                "{:<11} {:>6} {:>14} {:>14} {:>16} {:>16} {:>9} {:>9}",
                "scene",
                "tets",
                "wall off ms/s",
                "wall on ms/s",
                "loop extra ms/s",
                "writer CPU ms/s",
                "MB/s",
                "msgs/s"
            );
            for r in &rows {
                outln!(
                    "{:<11} {:>6} {:>14.1} {:>14.1} {:>16.1} {:>16.1} {:>9.3} {:>9.0}",
                    r.scene,
                    r.tets,
                    r.wall_ms_off,
                    r.wall_ms_on,
                    r.loop_overhead_ms,
                    r.writer_cpu_ms,
                    r.mb_per_s,
                    r.messages_per_s
                );
            }
        }
        "latency" => {
            use palpate::bench::latency;
            let rows = latency::run_all(&root, out, if quick { 2.0 } else { 10.0 })?;
            outln!("pose to wrench over DDS on loopback, box_rig (latency.csv; stages inside the server in us)");
            outln!(
                "{:<17} {:>6} {:>8} {:>9} {:>8} {:>13} {:>13} {:>13} {:>13} {:>13} {:>14}",
                "run", "sent", "answered", "median ms", "p99 ms", "wait med/p99", "step med/p99", "handoff", "publish", "haptic", "loop Hz/misses"
            );
            for r in &rows {
                let s = r.server.clone().unwrap_or_default();
                let pair = |a: f64, b: f64| format!("{a:.0}/{b:.0}");
                outln!(
                    "{:<17} {:>6} {:>8} {:>9.3} {:>8.3} {:>13} {:>13} {:>13} {:>13} {:>13} {:>14}",
                    r.run,
                    r.sent,
                    r.answered,
                    r.rtt_median_ms,
                    r.rtt_p99_ms,
                    pair(s.stage_wait_us_median, s.stage_wait_us_p99),
                    pair(s.step_us_median, s.step_us_p99),
                    pair(s.stage_handoff_us_median, s.stage_handoff_us_p99),
                    pair(s.stage_publish_us_median, s.stage_publish_us_p99),
                    pair(s.stage_haptic_us_median, s.stage_haptic_us_p99),
                    if r.server.is_some() {
                        format!("{:.1}/{}", s.achieved_rate, s.deadline_misses)
                    } else {
                        "-".into()
                    }
                );
            }
        }
        "haptic" => {
            use palpate::bench::haptic;
            let b = bar(haptic::count(quick) as u64);
            let rows = haptic::run_all(&root, out, quick, &b)?;
            b.finish_and_clear();
            outln!("press-slide-release, simulated hand and device (haptic.csv)");
            outln!(
                "{:<12} {:>5} {:<9} {:<7} {:>6} {:>6} {:>12} {:>12} {:>10} {:>9} {:>10} {:>9} {:>7}",
                "scene", "kHz", "render", "grip", "b Ns/m", "delay", "injected uJ", "final W mJ", "F error", "HF N", "mean F N", "max F N", "stable"
            );
            for r in &rows {
                outln!(
                    "{:<12} {:>5.0} {:<9} {:<7} {:>6.2} {:>4.0}ms {:>12.3} {:>12.4} {:>10.4} {:>9.5} {:>10.4} {:>9.4} {:>7}",
                    r.scene,
                    r.rate_hz * 1e-3,
                    r.mode,
                    r.grip,
                    r.device_damping,
                    r.delay * 1e3,
                    r.injected * 1e6,
                    r.final_work * 1e3,
                    r.force_error,
                    r.hf_rms,
                    r.mean_contact_force,
                    r.max_force,
                    r.stable
                );
            }
        }
        "soak" => {
            use palpate::bench::soak;
            let minutes = if quick { 0.5 } else { minutes };
            let python = std::env::var("PALPATE_PYTHON").unwrap_or_else(|_| "python3".into());
            eprintln!("soak: {minutes} min on {} with {} streamed probes; the recording is replayed afterwards", soak::SCENE, soak::TOOLS);
            let r = soak::run(&root, out, minutes, &python)?;
            outln!("soak of {} min, {} probes at 1 kHz, recording (soak.csv, soak_minutes.csv, soak.json)", r.minutes, r.tools);
            outln!("loop        {} ticks, {:.2} Hz, {} deadline misses ({} after a stall, {} stalls)", r.ticks, r.achieved_rate, r.deadline_misses, r.deadline_misses_stalled, r.stalls);
            let per: Vec<String> = r.per_minute.iter().map(|m| format!("{}({})", m.misses, m.misses_stalled)).collect();
            outln!("per minute  misses (after a stall): {}", per.join(" "));
            outln!("memory      RSS {:.1} MB at the start; {:.2} MB from {:.0} s, {:.2} MB in the last {:.0} s: {:+.2} % (medians without the visiting subscriber); at most {:.1} MB after start-up ({:+.2} %)", r.rss_mb_first, r.rss_mb_baseline, r.baseline_s, r.rss_mb_end, r.baseline_s, r.rss_growth_pct, r.rss_mb_peak_after, r.rss_peak_growth_pct);
            outln!("resident    anonymous {:.2} MB from {:.0} s, {:.2} MB at the end: {:+.2} %; file-backed (code paged in) {:.2} MB, {:.2} MB", r.anon_mb_baseline, r.baseline_s, r.anon_mb_end, r.anon_growth_pct, r.file_mb_baseline, r.file_mb_end);
            outln!("heap        in use at least {:.2} MB after start-up, {:.2} MB in the last {:.0} s: {:+.2} %", r.heap_mb_baseline, r.heap_mb_end, r.baseline_s, r.heap_growth_pct);
            outln!("inputs      {} poses sent, {} recorded ({} not delivered by DDS); {} inputs queued, {} in the file: {} lost", r.poses_sent, r.poses_recorded, r.poses_not_delivered, r.inputs_queued, r.inputs_recorded, r.inputs_lost);
            outln!("outputs     {} wrenches received, {} dropped by the publisher, {} decimated by the recorder (its backlog at most {:.1} MB); recording {:.1} MB{}", r.wrenches_received, r.outputs_dropped, r.recording_decimated, r.recording_backlog_peak_bytes as f64 / 1e6, r.recording_bytes as f64 / 1e6, r.recording_error.as_ref().map(|e| format!(", stopped: {e}")).unwrap_or_default());
            outln!("peers       {} of {} service calls answered; the subscriber came {} times, at least {} mesh states each", r.service_answered, r.service_calls, r.subscriber_visits, r.subscriber_min_mesh_state);
            match &r.replay_divergence {
                None => outln!("replay      verifies: {} ticks, {} outputs compared bit for bit ({:.0} s, the bench's peak RSS after it {:.0} MB)", r.replay_ticks, r.replay_compared, r.replay_s, r.replay_hwm_mb),
                Some(d) => outln!("replay      DIVERGES at {d}"),
            }
        }
        k => anyhow::bail!(
            "unknown bench '{k}' (expected accuracy, model, press, stability, speed, record, haptic, latency or soak)"
        ),
    }
    eprintln!("wrote CSV and plots to {}", out.display());
    Ok(())
}

/// Runs the model-error part of the accuracy harness and prints its table.
fn model_error_table(
    root: &std::path::Path,
    out: &std::path::Path,
    quick: bool,
    cases: &[String],
    b: indicatif::ProgressBar,
) -> anyhow::Result<()> {
    use palpate::bench::model_error;
    let rows = model_error::run_all(root, out, quick, cases, &b)?;
    b.finish_and_clear();
    outln!("\nmodel error (model_error.csv): RMS of the displacement field against linear FEM (with the same contact for the presses: FEM+c) and converged Neo-Hookean statics on the same mesh (for the block's press solved with the same contact: NH+c), beside the numerical error; for the cantilever its tip against Euler-Bernoulli and against linear FEM on a 4x refined mesh (the mesh's own error)");
    outln!(
        "{:<14} {:<11} {:<32} {:>6} {:>8} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9}",
        "case",
        "material",
        "setting",
        "stable",
        "step ms",
        "num err",
        "vs FEM",
        "vs NH",
        "drift",
        "sag err",
        "force N",
        "FEM+c N",
        "NH+c N",
        "Hertz N",
        "lateral",
        "FEM+c lat",
        "tip vs EB",
        "vs fine"
    );
    // A value that does not apply to a case (NaN) shows as "-".
    let cell = |v: f64, text: &dyn Fn(f64) -> String| {
        if v.is_finite() {
            text(v)
        } else {
            "-".to_string()
        }
    };
    let pc = |v: f64| cell(v, &|v| format!("{:.2} %", 100.0 * v));
    let n = |v: f64| cell(v, &|v| format!("{v:.4}"));
    for r in &rows {
        outln!(
            "{:<14} {:<11} {:<32} {:>6} {:>8.3} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9}",
            r.case,
            r.material,
            r.setting,
            r.stable,
            r.step_ms,
            pc(r.num_err),
            pc(r.err_linear),
            pc(r.err_neo_hookean),
            pc(r.drift),
            pc(r.sag_err),
            n(r.force),
            n(r.ref_force),
            n(r.nh_force),
            n(r.hertz),
            pc(r.lateral),
            pc(r.ref_lateral),
            pc(r.probe_dz / r.analytic_dz - 1.0),
            pc(r.probe_dz / r.refined_dz - 1.0)
        );
    }
    Ok(())
}
