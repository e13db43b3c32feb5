//! Figures: heat maps, dependence grids, line panels and relation graphs in both formats, written
//! atomically, and data that cannot be drawn refused.

use causarm_plot::{
    DependencePanel, DependenceStyle, GraphStyle, HeatMapData, HeatMapStyle, LinePanel, PlotError, RelationEdge,
    RelationGraph, Series, write_dependence_grid, write_heat_map, write_line_panels, write_relation_graph,
};
use std::path::Path;
use tempfile::TempDir;

fn temp_dir(name: &str) -> TempDir {
    tempfile::Builder::new().prefix(&format!("causarm-plot-{name}-")).tempdir().unwrap()
}

fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

fn no_temporaries(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name().into_string().unwrap();
        assert!(!name.starts_with('.') && !name.ends_with(".tmp"), "left over: {name}");
    }
}

fn names(names: &[&str]) -> Vec<String> {
    names.iter().map(|s| s.to_string()).collect()
}

#[test]
fn heat_maps_full_and_cropped_in_both_formats() {
    let inputs = names(&["theta_0", "theta_1", "ef_x", "mgt", "a_0", "a_mgt"]);
    let outputs = names(&["theta_0", "ef_x", "mgt"]);
    let values: Vec<f64> = (0..18).map(|k| f64::from(k % 7) * 0.01).collect();
    let full = HeatMapData::new(&values, &inputs, &outputs).unwrap();
    assert_eq!(full.get(5, 2), values[17]);
    assert_eq!(full.max(), 0.06);
    // The action rows alone, as a caller crops them.
    let crop = HeatMapData::new(&values[12..], &inputs[4..], &outputs).unwrap();
    assert_eq!(crop.get(1, 2), full.get(5, 2));
    let tmp = temp_dir("heat");
    let dir = tmp.path();
    let style = HeatMapStyle { title: "mean |phi|".into(), ..Default::default() };
    for (m, stem) in [(&full, "full"), (&crop, "actions")] {
        write_heat_map(m, dir.join(format!("{stem}.png")), &style).unwrap();
        write_heat_map(m, dir.join(format!("{stem}.svg")), &style).unwrap();
        let (w, h) = png_size(&std::fs::read(dir.join(format!("{stem}.png"))).unwrap());
        assert!(w > 200 && h > 150, "{stem}: {w} x {h}");
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("a_mgt") && svg.contains("mean |SHAP value|"));
    }
    // Overwriting an existing figure replaces it.
    write_heat_map(&crop, dir.join("full.png"), &style).unwrap();
    no_temporaries(dir);
    let err = write_heat_map(&full, dir.join("full.jpg"), &style).unwrap_err();
    assert!(matches!(err, PlotError::InvalidArgument(_)), "{err}");
    let err = HeatMapData::new(&values[1..], &inputs, &outputs).unwrap_err();
    assert!(matches!(err, PlotError::LengthMismatch { expected: 18, got: 17, .. }), "{err}");
    let mut bad = values.clone();
    bad[4] = f64::NAN;
    assert!(matches!(HeatMapData::new(&bad, &inputs, &outputs), Err(PlotError::NonFinite { index: 4, .. })));
    let empty = HeatMapData::new(&[], &[], &outputs).unwrap();
    assert!(matches!(write_heat_map(&empty, dir.join("empty.png"), &style), Err(PlotError::Empty(_))));
}

#[test]
fn dependence_grids_in_both_formats_and_bad_panels_refused() {
    let panel = |input: &str, output: &str, slope: f64| DependencePanel {
        input: input.into(),
        output: output.into(),
        points: (0..30).map(|k| (f64::from(k) / 10.0 - 1.5, slope * (f64::from(k) / 10.0 - 1.5))).collect(),
        pearson: slope.signum(),
        spearman: slope.signum(),
    };
    let panels = [panel("x0", "y0", 0.5), panel("x1", "y1", -2.0), panel("x2", "y0", 1e-4)];
    let tmp = temp_dir("dependence");
    let dir = tmp.path();
    for ext in ["png", "svg"] {
        write_dependence_grid(&panels, dir.join(format!("grid.{ext}")), &DependenceStyle::default()).unwrap();
    }
    let (w, h) = png_size(&std::fs::read(dir.join("grid.png")).unwrap());
    assert!(w >= 600 && h >= 300, "{w} x {h}");
    let svg = std::fs::read_to_string(dir.join("grid.svg")).unwrap();
    assert!(svg.contains("x1 \u{2192} y1") && svg.contains("contribution to y0") && svg.contains("Pearson r = -1.000"));
    no_temporaries(dir);
    let err = write_dependence_grid(&[], dir.join("x.png"), &DependenceStyle::default());
    assert!(matches!(err, Err(PlotError::Empty(_))));
    let mut bad = panel("x0", "y0", 1.0);
    bad.points[3].1 = f64::INFINITY;
    let err = write_dependence_grid(&[bad], dir.join("x.png"), &DependenceStyle::default());
    assert!(matches!(err, Err(PlotError::NonFinite { index: 7, .. })), "{err:?}");
    assert!(!dir.join("x.png").exists());
}

#[test]
fn line_panels_are_written_as_png_and_svg_and_bad_input_is_refused() {
    let tmp = temp_dir("lines");
    let dir = tmp.path();
    let panel = |name: &str| LinePanel {
        title: format!("{name} error"),
        x_label: "k".into(),
        y_label: "MAE".into(),
        series: vec![Series {
            name: "FM".into(),
            points: (1..=10).map(|k| (k as f64, 1e-3 * k as f64, 2e-4)).collect(),
        }],
    };
    for ext in ["png", "svg"] {
        let path = dir.join(format!("lines.{ext}"));
        write_line_panels(&[panel("joints"), panel("effector")], &path, (400, 300)).unwrap();
        assert!(std::fs::metadata(&path).unwrap().len() > 1000);
    }
    let svg = std::fs::read_to_string(dir.join("lines.svg")).unwrap();
    assert!(svg.contains("effector error"));
    assert!(write_line_panels(&[], dir.join("x.png"), (400, 300)).is_err());
    let mut bad = panel("nan");
    bad.series[0].points[0].1 = f64::NAN;
    assert!(write_line_panels(&[bad], dir.join("x.png"), (400, 300)).is_err());
    assert!(!dir.join("x.png").exists());
}

#[test]
fn relation_graphs_in_both_formats_and_bad_edges_refused() {
    let tmp = temp_dir("graph");
    let dir = tmp.path();
    let edge = |from, to, strength, kind| RelationEdge { from, to, strength, kind };
    let mut graph = RelationGraph {
        left: vec!["a_0".into(), "a_mgt".into()],
        right: vec!["theta_0_next".into(), "obj_x_next".into(), "mgt_next".into()],
        edges: vec![edge(0, 0, 1.0, 0), edge(0, 1, 0.3, 1), edge(1, 2, 0.05, 0)],
        kinds: vec![("both".into(), (0, 0, 0)), ("SHAP only".into(), (230, 120, 0))],
    };
    let style = GraphStyle { title: "actions on s(t+1)".into(), ..GraphStyle::default() };
    write_relation_graph(&graph, dir.join("g.svg"), &style).unwrap();
    write_relation_graph(&graph, dir.join("g.png"), &style).unwrap();
    let svg = std::fs::read_to_string(dir.join("g.svg")).unwrap();
    assert!(svg.contains("a_mgt") && svg.contains("obj_x_next") && svg.contains("SHAP only"));
    let (w, h) = png_size(&std::fs::read(dir.join("g.png")).unwrap());
    assert!(w > 300 && h > 100, "{w} x {h}");
    no_temporaries(dir);
    graph.edges.push(edge(2, 0, 0.5, 0));
    let err = write_relation_graph(&graph, dir.join("bad.svg"), &style).unwrap_err();
    assert!(matches!(err, PlotError::InvalidArgument(_)), "{err}");
    graph.edges.pop();
    graph.edges.push(edge(0, 0, f64::NAN, 0));
    assert!(write_relation_graph(&graph, dir.join("bad.svg"), &style).is_err());
    assert!(!dir.join("bad.svg").exists());
}
