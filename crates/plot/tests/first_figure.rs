//! A figure's layout does not depend on what the process drew before it.

/// The first figure a process lays out is measured with the embedded font like every later one:
/// a heat map drawn first has the bytes of the same heat map drawn again. (This file is its own
/// process, with this one test, so that nothing draws before it.)
#[test]
fn a_heat_map_drawn_first_is_the_one_drawn_again() {
    use causarm_plot::{HeatMapData, HeatMapStyle, write_heat_map};
    let dir = tempfile::tempdir().unwrap();
    let (inputs, outputs) = (["a_0".to_string(), "a_mgt".into()], ["theta_0".to_string(), "obj_x".into()]);
    let map = HeatMapData::new(&[0.5, 0.1, 0.0, 0.9], &inputs, &outputs).unwrap();
    let style = HeatMapStyle { title: "first of the process".into(), ..HeatMapStyle::default() };
    let (first, again) = (dir.path().join("first.png"), dir.path().join("again.png"));
    write_heat_map(&map, &first, &style).unwrap();
    write_heat_map(&map, &again, &style).unwrap();
    assert_eq!(std::fs::read(&first).unwrap(), std::fs::read(&again).unwrap());
}
