//! Offscreen rendering (feature `render`): the pixels show the arm where the arm is, the table and
//! the cube where they are. Each frame is also written to `CARGO_TARGET_TMPDIR/render/` to look at.

use causarm_sim::render::{Camera, Frame, Renderer, clip};
use causarm_sim::{Command, JointTarget, MagnetSwitch, Scene, SceneConfig};
use mujoco_rs::prelude::*;

const W: u32 = 320;
const H: u32 = 240;

/// World positions of bodies `names` in `scene`'s current state (MuJoCo's kinematics on a data
/// of its own).
fn body_positions(scene: &Scene, names: &[&str]) -> Vec<[f64; 3]> {
    let mut data = MjData::new(scene.model());
    data.qpos_mut().copy_from_slice(scene.qpos());
    data.kinematics();
    names
        .iter()
        .map(|n| {
            let id = scene.model().name_to_id(MjtObjBase::mjOBJ_BODY, n).unwrap_or_else(|| panic!("no body {n}"));
            data.xpos()[id]
        })
        .collect()
}

fn midpoint(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| 0.5 * (a[i] + b[i]))
}

/// The median colour of the 5 x 5 pixels around where `point_m` appears.
fn colour_at(renderer: &Renderer, frame: &Frame, point_m: [f64; 3]) -> [u8; 3] {
    let [x, y] = renderer.project(point_m).unwrap_or_else(|| panic!("{point_m:?} is not in the frame"));
    let (x, y) = (x as i64, y as i64);
    let mut patch: Vec<[u8; 3]> = Vec::new();
    for dy in -2..=2 {
        for dx in -2..=2 {
            patch.extend(frame.pixel((x + dx) as u32, (y + dy) as u32));
        }
    }
    let median = |c: usize| {
        let mut v: Vec<u8> = patch.iter().map(|p| p[c]).collect();
        v.sort_unstable();
        v[v.len() / 2]
    };
    [median(0), median(1), median(2)]
}

/// Whether a lit pixel has the hue of `rgba` (a material's colour): its channels in the same
/// proportions, whatever the shading, within `tolerance` of the sum's share.
fn has_hue(pixel: [u8; 3], rgba: [f64; 3], tolerance: f64) -> bool {
    let sum_p: f64 = pixel.iter().map(|&c| f64::from(c)).sum();
    let sum_m: f64 = rgba.iter().sum();
    sum_p > 60.0 && (0..3).all(|c| (f64::from(pixel[c]) / sum_p - rgba[c] / sum_m).abs() <= tolerance)
}

fn save(frame: &Frame, name: &str) -> std::path::PathBuf {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("render");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.png"));
    std::fs::write(&path, frame.to_png().unwrap()).unwrap();
    path
}

const ARM: [f64; 3] = [1.0, 0.45, 0.05];
const TABLE: [f64; 3] = [0.55, 0.42, 0.3];

/// The iiwa (orange links), the brown table and the cube in its random colour, from each camera:
/// each where its world position projects; the picture changes when the arm moves, and the
/// magnet's face is red while the magnet is on.
#[test]
fn pixels_show_the_arm_the_table_and_the_cube() {
    let mut scene = Scene::new(SceneConfig::iiwa(1)).unwrap();
    // A seed whose cube is brightly coloured, so that its hue is measurable under any shading.
    let seed = (0..100).find(|&s| scene.reset(s).unwrap().cubes[0].colour.iter().any(|&c| c > 0.7)).unwrap();
    let obs = scene.reset(seed).unwrap();
    let cube = obs.cubes[0].clone();
    let mut renderer = Renderer::new(&scene, W, H).unwrap();
    let at = body_positions(&scene, &["link3", "link4", "link5"]);
    // The middle of the upper arm's capsules (on their axes), a table point no object covers,
    // and the centre of the cube's top face.
    let arm = midpoint(at[0], at[1]);
    let forearm = midpoint(at[1], at[2]);
    let table = [-0.6, -0.4, 0.0];
    let cube_top = [cube.position_m[0], cube.position_m[1], cube.position_m[2] + 0.02];
    for camera in Camera::ALL {
        let frame = renderer.render(&scene, camera).unwrap();
        let path = save(&frame, camera.name());
        assert_eq!((frame.width(), frame.height()), (W, H));
        for (what, point, hue) in [("arm", arm, ARM), ("forearm", forearm, ARM), ("table", table, TABLE)] {
            let seen = colour_at(&renderer, &frame, point);
            assert!(has_hue(seen, hue, 0.08), "{camera}: {what} at {point:?} is {seen:?} in {}", path.display());
        }
        let seen = colour_at(&renderer, &frame, cube_top);
        assert!(
            has_hue(seen, cube.colour, 0.12),
            "{camera}: the cube ({:?}) is {seen:?} in {}",
            cube.colour,
            path.display()
        );
        assert_eq!(renderer.render(&scene, camera).unwrap(), frame, "{camera}: the same state, the same pixels");
    }
    // The magnet's face turns red while the magnet is on.
    let face = |scene: &Scene| midpoint(body_positions(scene, &["magnet"])[0], scene.observe().effector_position_m);
    let off = renderer.render(&scene, Camera::Side).unwrap();
    let seen_off = colour_at(&renderer, &off, face(&scene));
    scene.step(&Command { joints: JointTarget::Delta(&[0.0; 7]), magnet: MagnetSwitch::On }).unwrap();
    let on = renderer.render(&scene, Camera::Side).unwrap();
    let seen_on = colour_at(&renderer, &on, face(&scene));
    save(&on, "magnet-on");
    // The face is a few pixels wide here: red dominates where it is drawn, not its exact hue.
    let red = |p: [u8; 3]| u16::from(p[0]) > 2 * u16::from(p[1]) && u16::from(p[0]) > 2 * u16::from(p[2]);
    assert!(red(seen_on), "the magnet is on: its face is {seen_on:?}, {seen_off:?} off");
    assert!(!red(seen_off), "the magnet is off: its face is {seen_off:?}");
    let before = renderer.render(&scene, Camera::Front).unwrap();
    let delta = [0.6, 0.3, 0.0, -0.4, 0.0, 0.0, 0.0];
    for _ in 0..20 {
        scene.step(&Command { joints: JointTarget::Delta(&delta), magnet: MagnetSwitch::Keep }).unwrap();
    }
    let after = renderer.render(&scene, Camera::Front).unwrap();
    let changed = before.rgb().chunks_exact(3).zip(after.rgb().chunks_exact(3)).filter(|(a, b)| a != b).count();
    assert!(changed > 500, "the arm moved but only {changed} pixels changed");
    let frames = [before, after];
    let sheet = clip::contact_sheet(&frames, 2, 4, [255; 3]).unwrap();
    save(&sheet, "moved");
}

/// The Panda (white links) renders too, from a renderer of another size, and each camera frames
/// its whole reach; a renderer refuses a scene of another model, a size out of range and an
/// unknown camera name.
#[test]
fn panda_and_refusals() {
    let scene = Scene::new(SceneConfig::panda()).unwrap();
    let mut renderer = Renderer::new(&scene, 200, 150).unwrap();
    let frame = renderer.render(&scene, Camera::Side).unwrap();
    save(&frame, "panda-side");
    let at = body_positions(&scene, &["link3", "link4"]);
    let seen = colour_at(&renderer, &frame, midpoint(at[0], at[1]));
    assert!(seen.iter().all(|&c| c > 120) && has_hue(seen, [1.0; 3], 0.05), "the white Panda is {seen:?}");

    // Each camera frames the arm's whole reach: up to 1.3 m above the base, 0.85 m to either
    // side and over the cubes' area on the table.
    for camera in Camera::ALL {
        renderer.render(&scene, camera).unwrap();
        for p in [[0.0, 0.0, 1.3], [0.85, 0.25, 0.0], [-0.85, 0.25, 0.0], [0.0, -0.5, 0.0], [0.0, 0.85, 0.0]] {
            assert!(renderer.project(p).is_some(), "{camera}: {p:?} is out of the frame");
        }
    }

    let iiwa = Scene::new(SceneConfig::iiwa(2)).unwrap();
    let err = renderer.render(&iiwa, Camera::Side).unwrap_err().to_string();
    assert!(err.contains("the renderer was built for"), "{err}");
    let err = Renderer::new(&scene, 0, 10).unwrap_err().to_string();
    assert!(err.contains("frame width 0 px is not in 1..=4096"), "{err}");
    let err = Camera::from_name("back").unwrap_err().to_string();
    assert!(err.contains("unknown camera `back` (known: front, side, top)"), "{err}");
    assert_eq!(Camera::from_name("top").unwrap(), Camera::Top);
}
