//! Training curves: reading a run folder (resumed-run duplicates, key fallback, named errors)
//! and the drawn pixels of `plot-curves`.

use std::path::Path;
use std::process::Command;

use sim_harness::curves::{CurvesError, CurvesLayout, RUN_COLOURS, RunCurves, plot_curves};

fn write(p: &Path, s: &str) {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, s).unwrap();
}

/// A run folder whose `metrics.jsonl` is `metrics` and whose `curve/` holds `reports`
/// (`(step, success rate)`), read back as run "X".
fn read_run(metrics: &str, reports: &[(u64, f64)]) -> Result<RunCurves, CurvesError> {
    let t = tempfile::tempdir().unwrap();
    write(&t.path().join("metrics.jsonl"), metrics);
    for &(step, sr) in reports {
        write(
            &t.path().join(format!("curve/step{step}.eval.json")),
            &report(sr),
        );
    }
    RunCurves::read("X", t.path(), None)
}

fn report(sr: f64) -> String {
    format!("{{\"env\": \"pointmaze-medium-navigate-v0\", \"success_rate\": {sr}, \"tasks\": []}}")
}

/// A hierarchical run killed after step 3000 and resumed from its step-2000 checkpoint: steps
/// 3000 is logged twice, the second (resumed) line must win.
fn hierarchical_run(dir: &Path) {
    let lines = [
        r#"{"step": 1000, "value/loss": 1.0, "val/value/loss": 1.5, "low_actor/loss": 3.0, "actor/loss": 99}"#,
        r#"{"step": 2000, "value/loss": 0.5, "val/value/loss": 0.8, "low_actor/loss": 2.0}"#,
        r#"{"step": 3000, "value/loss": 7.0, "val/value/loss": 7.0, "low_actor/loss": 7.0}"#,
        "",
        r#"{"step": 3000, "value/loss": 0.25, "val/value/loss": 0.4, "low_actor/loss": 1.5}"#,
        r#"{"step": 4000, "value/loss": 0.1, "val/value/loss": null, "low_actor/loss": 1.0}"#,
    ];
    write(&dir.join("metrics.jsonl"), &(lines.join("\n") + "\n"));
    write(&dir.join("curve/step2000.eval.json"), &report(0.2));
    write(&dir.join("curve/step4000.eval.json"), &report(0.3)); // replaced by the final report
    write(&dir.join("curve/policy.bin"), "not a report");
    write(&dir.join("final.json"), &report(0.6));
}

#[test]
fn reads_a_resumed_run_last_line_per_step_wins() {
    let t = tempfile::tempdir().unwrap();
    hierarchical_run(t.path());
    let r = RunCurves::read("LAVL", t.path(), Some(&t.path().join("final.json"))).unwrap();
    assert_eq!(
        r.value_loss,
        vec![(1000.0, 1.0), (2000.0, 0.5), (3000.0, 0.25), (4000.0, 0.1)]
    );
    // null is not a value: step 4000 has no validation loss.
    assert_eq!(
        r.val_value_loss,
        vec![(1000.0, 1.5), (2000.0, 0.8), (3000.0, 0.4)]
    );
    // low_actor/loss is preferred over actor/loss when a run logs it.
    assert_eq!(r.actor_loss[0], (1000.0, 3.0));
    // The final report is the point at the last logged step.
    assert_eq!(r.success, vec![(2000.0, 0.2), (4000.0, 0.6)]);
}

#[test]
fn flat_agent_actor_loss_falls_back_to_actor_loss() {
    let r = read_run(
        "{\"step\": 10, \"value/loss\": 0.5, \"actor/loss\": 4.0}\n",
        &[],
    )
    .unwrap();
    assert_eq!(r.actor_loss, vec![(10.0, 4.0)]);
    assert!(r.success.is_empty());
}

#[test]
fn rejects_a_metrics_line_that_is_not_json() {
    let e = read_run(
        "{\"step\": 10, \"value/loss\": 0.5}\n{\"step\": 20, \"val\n",
        &[],
    )
    .unwrap_err();
    assert!(matches!(e, CurvesError::Parse { .. }));
    let msg = e.to_string();
    assert!(msg.contains("metrics.jsonl line 2"), "{msg}");
}

#[test]
fn rejects_a_metrics_line_without_a_step() {
    let msg = read_run("{\"value/loss\": 0.5}\n", &[])
        .unwrap_err()
        .to_string();
    assert!(msg.contains("line 1") && msg.contains("`step`"), "{msg}");
}

#[test]
fn rejects_a_report_without_a_success_rate_in_range() {
    let msg = read_run("{\"step\": 10}\n", &[(10, 1.5)])
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("step10.eval.json") && msg.contains("success_rate") && msg.contains("1.5"),
        "{msg}"
    );
}

#[test]
fn rejects_a_missing_metrics_file() {
    let t = tempfile::tempdir().unwrap();
    let e = RunCurves::read("X", t.path(), None).unwrap_err();
    assert!(matches!(e, CurvesError::Io { .. }), "{e}");
    assert!(e.to_string().contains("metrics.jsonl"));
}

#[test]
fn layout_maps_axes_ends_to_the_plot_box() {
    let runs = [RunCurves {
        label: "A".into(),
        success: vec![(0.0, 0.0), (5000.0, 1.0)],
        value_loss: vec![(5000.0, 0.02), (1000.0, 3.0)],
        ..Default::default()
    }];
    let l = CurvesLayout::new(&runs);
    assert_eq!(l.max_step, 5000.0);
    // 0.02 .. 3.0 widened to whole decades: 10^-2 .. 10^1.
    assert_eq!(l.y_range[1], (-2.0, 1.0));
    let ((x0, y0), (x1, y1)) = l.plot_box(0);
    assert_eq!(l.to_pixel(0, (0.0, 0.0)), Some((x0, y1)));
    assert_eq!(l.to_pixel(0, (5000.0, 1.0)), Some((x1, y0)));
    let ((_, ly0), (lx1, _)) = l.plot_box(1);
    assert_eq!(l.to_pixel(1, (5000.0, 10.0)), Some((lx1, ly0)));
    assert_eq!(l.to_pixel(1, (5000.0, 0.0)), None);
}

fn pixel(img: &[u8], w: u32, (x, y): (i32, i32)) -> [u8; 3] {
    let i = 3 * (y as usize * w as usize + x as usize);
    [img[i], img[i + 1], img[i + 2]]
}

/// Drawn into an in-memory bitmap by the renderer the PNG uses (there is no PNG decoder among
/// the dependencies).
#[test]
fn success_points_are_drawn_in_each_runs_colour() {
    use plotters::prelude::*;
    let t = tempfile::tempdir().unwrap();
    hierarchical_run(t.path());
    let a = RunCurves::read("LAVL", t.path(), Some(&t.path().join("final.json"))).unwrap();
    let mut b = a.clone();
    b.label = "HIQL".into();
    b.success = vec![(1000.0, 0.9)];
    let runs = [a, b];
    let layout = CurvesLayout::new(&runs);
    let (w, h) = layout.canvas();
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        sim_harness::curves::render_curves(&root, "test", &runs).unwrap();
        root.present().unwrap();
    }
    for (r, run) in runs.iter().enumerate() {
        for &p in &run.success {
            let px = layout.to_pixel(0, p).unwrap();
            let c = RUN_COLOURS[r];
            assert_eq!(
                pixel(&buf, w, px),
                [c.0, c.1, c.2],
                "{} at {p:?}",
                run.label
            );
        }
    }
    // Far from any curve the plot box is white.
    let ((x0, y0), _) = layout.plot_box(0);
    assert_eq!(pixel(&buf, w, (x0 + 3, y0 + 30)), [255, 255, 255]);
}

#[test]
fn plot_curves_command_writes_a_png() {
    let t = tempfile::tempdir().unwrap();
    let run = t.path().join("run");
    hierarchical_run(&run);
    let out = t.path().join("fig/curves.png");
    let plot_command = |runs: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_sim-harness"));
        c.args(["plot-curves", "--title", "pointmaze"]);
        for label in runs {
            c.arg("--run").arg(format!("{label}={}", run.display()));
        }
        c.arg("--final")
            .arg(run.join("final.json"))
            .arg("--out")
            .arg(&out);
        c.output().unwrap()
    };
    let o = plot_command(&["LAVL"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let png = std::fs::read(&out).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let w = u32::from_be_bytes(png[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(png[20..24].try_into().unwrap());
    let runs = [RunCurves::read("LAVL", &run, Some(&run.join("final.json"))).unwrap()];
    assert_eq!((w, h), CurvesLayout::new(&runs).canvas());
    // --final must pair with --run.
    let o = plot_command(&["A", "B"]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--final: expected one per --run (2), found 1")
    );
    assert!(plot_curves(&out, "x", &[]).is_err());
}
