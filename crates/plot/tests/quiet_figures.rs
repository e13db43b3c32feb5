//! Figures are drawn without a word from the libraries underneath: usvg and tiny-skia log a
//! warning for an SVG element they cannot draw (a polyline of one point, a stroke of zero length),
//! and the experiments' log subscriber would print it in the user's terminal. This file is its own
//! process, so the capturing logger sees only these figures.

use causarm_plot::{LinePanel, Series, write_line_panels};
use std::sync::Mutex;

struct Capture(Mutex<Vec<String>>);

impl log::Log for Capture {
    fn enabled(&self, _: &log::Metadata) -> bool {
        true
    }
    fn log(&self, record: &log::Record) {
        if record.level() <= log::Level::Warn {
            self.0.lock().unwrap().push(format!("{}: {}", record.target(), record.args()));
        }
    }
    fn flush(&self) {}
}

static LOGGER: Capture = Capture(Mutex::new(Vec::new()));

fn warnings() -> Vec<String> {
    std::mem::take(&mut *LOGGER.0.lock().unwrap())
}

#[test]
fn degenerate_series_are_drawn_without_library_warnings() {
    log::set_logger(&LOGGER).unwrap();
    log::set_max_level(log::LevelFilter::Trace);
    let tmp = tempdir("quiet");
    let dir = tmp.path();
    let series = |name: &str, points: Vec<(f64, f64, f64)>| Series { name: name.into(), points };
    let panels = [
        LinePanel {
            title: "a one-point series beside a line".into(),
            x_label: "x [m]".into(),
            y_label: "y [m]".into(),
            series: vec![
                series("planned", vec![(0.1, 0.2, 0.0), (0.2, 0.25, 0.0), (0.3, 0.2, 0.0)]),
                series("goal", vec![(0.25, 0.3, 0.0)]),
            ],
        },
        LinePanel {
            title: "a series that never moves".into(),
            x_label: "x [m]".into(),
            y_label: "z [m]".into(),
            series: vec![series("executed", vec![(0.4, 0.05, 0.0); 5]), series("goal", vec![(0.4, 0.05, 0.0)])],
        },
        LinePanel {
            title: "one point in all".into(),
            x_label: "epoch".into(),
            y_label: "loss".into(),
            series: vec![series("only", vec![(1.0, 0.6, 0.1)])],
        },
    ];
    for ext in ["svg", "png"] {
        let path = dir.join(format!("degenerate.{ext}"));
        write_line_panels(&panels, &path, (380, 360)).unwrap();
        assert!(std::fs::metadata(&path).unwrap().len() > 1000, "{ext}: too small to be a figure");
        assert_eq!(warnings(), Vec::<String>::new(), "{ext}: the libraries warned");
    }
    let svg = std::fs::read_to_string(dir.join("degenerate.svg")).unwrap();
    for polyline in svg.split("<polyline").skip(1) {
        let points = polyline.split("points=\"").nth(1).and_then(|s| s.split('"').next()).unwrap_or("");
        assert!(points.split_whitespace().count() >= 2, "a polyline of fewer than 2 points: {points:?}");
    }
}

fn tempdir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("causarm-plot-{name}-")).tempdir().unwrap()
}
