//! Building the scene's MJCF (the robot's document with the table, the cubes and the magnet
//! welds) and finding the objects the scene drives in the compiled model.

use super::Ids;
use crate::{Robot, SceneConfig, SimError};
use mujoco_rs::prelude::*;

const ENV_CONTYPE: &str = r#"contype="1" conaffinity="1""#;

pub(super) fn mj_message(e: &MjModelError) -> String {
    match e {
        MjModelError::LoadFailed(msg) => msg.trim().to_owned(),
        other => format!("{other:?}"),
    }
}

impl Ids {
    pub(super) fn find(config: &SceneConfig, model: &MjModel) -> Result<Self, SimError> {
        let id = |kind: MjtObjBase, kind_name: &'static str, name: &str| {
            model
                .name_to_id(kind, name)
                .ok_or_else(|| SimError::MissingObject { kind: kind_name, name: name.to_owned() })
        };
        let mut joint_names: Vec<String> = (1..=7).map(|i| format!("joint{i}")).collect();
        let mut actuator_names: Vec<Vec<String>> = (1..=7).map(|i| vec![format!("act{i}")]).collect();
        if config.robot == Robot::Panda {
            joint_names.push("finger_left".into());
            let coupled = model.name_to_id(MjtObjBase::mjOBJ_ACTUATOR, "act_gripper").is_some();
            actuator_names.push(if coupled {
                vec!["act_gripper".into()]
            } else {
                vec!["act_finger_left".into(), "act_finger_right".into()]
            });
        }
        let mut qpos = Vec::new();
        let mut dof = Vec::new();
        let mut range = Vec::new();
        for name in &joint_names {
            let j = id(MjtObjBase::mjOBJ_JOINT, "joint", name)?;
            qpos.push(model.jnt_qposadr()[j] as usize);
            dof.push(model.jnt_dofadr()[j] as usize);
            range.push(model.jnt_range()[j]);
        }
        let actuators = actuator_names
            .iter()
            .map(|names| names.iter().map(|n| id(MjtObjBase::mjOBJ_ACTUATOR, "actuator", n)).collect())
            .collect::<Result<Vec<Vec<usize>>, _>>()?;
        let magnet_body =
            if config.robot.has_magnet() { Some(id(MjtObjBase::mjOBJ_BODY, "body", "magnet")?) } else { None };
        let mut cube_bodies = Vec::new();
        let mut cube_geoms = Vec::new();
        let mut cube_qpos = Vec::new();
        let mut welds = Vec::new();
        for i in 0..config.cubes {
            cube_bodies.push(id(MjtObjBase::mjOBJ_BODY, "body", &format!("cube{i}"))?);
            cube_geoms.push(id(MjtObjBase::mjOBJ_GEOM, "geom", &format!("cube{i}_geom"))?);
            let j = id(MjtObjBase::mjOBJ_JOINT, "joint", &format!("cube{i}_free"))?;
            cube_qpos.push(model.jnt_qposadr()[j] as usize);
            if magnet_body.is_some() {
                welds.push(id(MjtObjBase::mjOBJ_EQUALITY, "equality", &format!("magnet_cube{i}"))?);
            }
        }
        Ok(Ids {
            qpos,
            dof,
            actuators,
            range,
            ef_site: id(MjtObjBase::mjOBJ_SITE, "site", "ef")?,
            magnet_body,
            cube_bodies,
            cube_geoms,
            cube_qpos,
            welds,
        })
    }
}

/// The scene MJCF: the robot's document with the table, the cubes and the magnet welds added.
/// MJCF allows a section (`worldbody`, `equality`) to appear more than once, so the additions are
/// whole sections placed before the closing tag.
pub(super) fn compose(config: &SceneConfig, robot_mjcf: &str) -> Result<String, SimError> {
    let close = robot_mjcf
        .rfind("</mujoco>")
        .ok_or_else(|| SimError::Mjcf("the robot MJCF has no closing </mujoco> tag".into()))?;
    let h = config.cube_size_m / 2.0;
    let mut extra = String::new();
    extra.push_str("\n  <worldbody>\n");
    extra.push_str(r#"    <light name="scene_light" pos="0 0 3" dir="0 0 -1" directional="true"/>"#);
    extra.push('\n');
    // The table top spans TABLE_X_M x TABLE_Y_M (a test checks the compiled geom against them).
    extra.push_str(&format!(
        r#"    <geom name="table" type="box" size="1.0 1.0 0.025" pos="0 0.25 -0.025" rgba="0.55 0.42 0.3 1" friction="1 0.005 0.0001" {ENV_CONTYPE}/>"#
    ));
    extra.push('\n');
    for i in 0..config.cubes {
        let x = 0.3 * i as f64;
        extra.push_str(&format!(
            r#"    <body name="cube{i}" pos="{x} 0.6 {h}"><freejoint name="cube{i}_free"/><geom name="cube{i}_geom" type="box" size="{h} {h} {h}" mass="{m}" friction="1 0.005 0.0001" {ENV_CONTYPE}/></body>"#,
            m = config.cube_mass_kg
        ));
        extra.push('\n');
    }
    extra.push_str("  </worldbody>\n");
    if config.robot.has_magnet() && config.cubes > 0 {
        extra.push_str("  <equality>\n");
        for i in 0..config.cubes {
            extra.push_str(&format!(
                r#"    <weld name="magnet_cube{i}" body1="magnet" body2="cube{i}" active="false" solref="0.01 1"/>"#
            ));
            extra.push('\n');
        }
        extra.push_str("  </equality>\n");
    }
    let mut xml = String::with_capacity(robot_mjcf.len() + extra.len());
    xml.push_str(&robot_mjcf[..close]);
    xml.push_str(&extra);
    xml.push_str(&robot_mjcf[close..]);
    Ok(xml)
}
