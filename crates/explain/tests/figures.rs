//! Figures: PNG and SVG heat maps (full and cropped) and dependence grids, written atomically.

mod common;

use causarm_explain::{
    Activation, DeepExplainer, DependenceStyle, ExplainError, FeatureNames, HeatMap, HeatMapStyle,
    write_dependence_grid, write_heat_map,
};
use common::*;
use std::path::PathBuf;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("causarm-explain-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

fn no_temporaries(dir: &PathBuf) {
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name().into_string().unwrap();
        assert!(!name.starts_with('.') && !name.ends_with(".tmp"), "left over: {name}");
    }
}

#[test]
fn heat_maps_full_and_cropped_in_both_formats() {
    let model = heads_model(1, 6, 8, 4, &[2, 1]);
    let phi = DeepExplainer::new(&model, &data(2, 10, 6)).unwrap().explain(&data(3, 8, 6)).unwrap();
    let names = FeatureNames::new(["theta_0", "theta_1", "ef_x", "mgt", "a_0", "a_mgt"], ["theta_0", "ef_x", "mgt"]);
    let map = phi.mean_abs().with_names(names).unwrap();
    let crop = map.crop_inputs(4..6).unwrap();
    assert_eq!((crop.inputs(), crop.outputs()), (2, 3));
    assert_eq!(crop.get(1, 2), map.get(5, 2));
    assert_eq!(crop.names().inputs(), ["a_0", "a_mgt"]);
    let dir = temp_dir("heat");
    let style = HeatMapStyle { title: "mean |phi|".into(), ..Default::default() };
    for (m, stem) in [(&map, "full"), (&crop, "actions")] {
        write_heat_map(m, dir.join(format!("{stem}.png")), &style).unwrap();
        write_heat_map(m, dir.join(format!("{stem}.svg")), &style).unwrap();
        let (w, h) = png_size(&std::fs::read(dir.join(format!("{stem}.png"))).unwrap());
        assert!(w > 200 && h > 150, "{stem}: {w} x {h}");
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("a_mgt") && svg.contains("mean |SHAP value|"));
    }
    // Overwriting an existing figure replaces it.
    write_heat_map(&crop, dir.join("full.png"), &style).unwrap();
    no_temporaries(&dir);
    let err = write_heat_map(&map, dir.join("full.jpg"), &style).unwrap_err();
    assert!(matches!(err, ExplainError::InvalidArgument(_)), "{err}");
    assert!(matches!(map.crop_inputs(4..9), Err(ExplainError::InvalidArgument(_))));
    let err = phi.mean_abs().with_names(FeatureNames::generic(5, 3)).unwrap_err();
    assert!(matches!(err, ExplainError::LengthMismatch { expected: 6, got: 5, .. }), "{err}");
    assert!(HeatMap::new(vec![1.0; 5], FeatureNames::generic(2, 3)).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dependence_grid_reports_correlations() {
    // A linear model: each input's contribution is w (x - mean b), perfectly correlated with x.
    let model = chain(4, &[3, 2], &[Activation::Identity]);
    let rows = data(5, 30, 3);
    let phi = DeepExplainer::new(&model, &data(6, 20, 3)).unwrap().explain(&rows).unwrap();
    let names = FeatureNames::generic(3, 2);
    let dir = temp_dir("dependence");
    let pairs = [(0, 0), (1, 1), (2, 0)];
    for ext in ["png", "svg"] {
        let stats = write_dependence_grid(
            &phi,
            &rows,
            &pairs,
            &names,
            dir.join(format!("grid.{ext}")),
            &DependenceStyle::default(),
        )
        .unwrap();
        assert_eq!(stats.len(), 3);
        for (s, &(i, j)) in stats.iter().zip(&pairs) {
            assert_eq!((s.input, s.output), (i, j));
            let w = model.layers()[0].weight(j, i);
            assert!((s.pearson - w.signum()).abs() < 1e-9 && (s.spearman - w.signum()).abs() < 1e-9, "{s:?}");
            assert!((s.mean_abs - phi.mean_abs().get(i, j)).abs() < 1e-12);
        }
    }
    let (w, h) = png_size(&std::fs::read(dir.join("grid.png")).unwrap());
    assert!(w >= 600 && h >= 300, "{w} x {h}");
    no_temporaries(&dir);
    let err = write_dependence_grid(&phi, &rows, &[(3, 0)], &names, dir.join("x.png"), &DependenceStyle::default());
    assert!(matches!(err, Err(ExplainError::IndexOutOfRange { what: "input", index: 3, len: 3 })));
    let err = write_dependence_grid(&phi, &rows, &[], &names, dir.join("x.png"), &DependenceStyle::default());
    assert!(matches!(err, Err(ExplainError::Empty(_))));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn line_panels_are_written_as_png_and_svg_and_bad_input_is_refused() {
    use causarm_explain::{LinePanel, Series, write_line_panels};
    let dir = std::env::temp_dir().join(format!("causarm-explain-lines-{}", std::process::id()));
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
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn relation_graphs_in_both_formats_and_bad_edges_refused() {
    use causarm_explain::{GraphStyle, RelationEdge, RelationGraph, write_relation_graph};
    let dir = temp_dir("graph");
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
    no_temporaries(&dir);
    graph.edges.push(edge(2, 0, 0.5, 0));
    let err = write_relation_graph(&graph, dir.join("bad.svg"), &style).unwrap_err();
    assert!(matches!(err, ExplainError::InvalidArgument(_)), "{err}");
    graph.edges.pop();
    graph.edges.push(edge(0, 0, f64::NAN, 0));
    assert!(write_relation_graph(&graph, dir.join("bad.svg"), &style).is_err());
    assert!(!dir.join("bad.svg").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
