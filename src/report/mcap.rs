//! The run as an MCAP file (`flight.mcap`) for robotics viewers: Foxglove opens it as it is
//! (3D panel on `/scene`, plots on `/state`), and so do other MCAP readers.
//!
//! Why MCAP and not rerun's `.rrd`: MCAP is an open, documented container that Foxglove, rerun
//! (its MCAP importer) and the ROS 2 tools read; the `mcap` crate is small and pure Rust, where
//! rerun's SDK would bring hundreds of crates to every build. Messages are JSON with JSON
//! schemas, so the file can be read without code generation.
//!
//! Channels, one message per control step at its simulated time:
//! - `/scene`, `foxglove.SceneUpdate`: the plates (boxes at their thickness, where they are at
//!   that time), the quadrotor's box at its attitude, the load's ball, the cable, and the plan
//!   the MPC held (the load's and the quadrotor's paths), in frame `world` (z up, metres).
//! - `/state`, `quadpulley.State`: time, load position and velocity, cable length, attitude
//!   (rad), inputs, the true clearance per body (m) and the planner's step time (ms).
//!
//! Time: a message's log time (and its entities' timestamps) is the run's wall-clock start
//! ([`RunResult::started_unix_ns`]) plus the step's simulated time, so a viewer shows the day
//! the run was made, not 1970; `t_s` in `/state` stays the simulated time, and the metadata
//! record `quadpulley` holds the start as `start_unix_ns`.

use crate::model::{idx, quadrotor_position, rotation};
use crate::sim::RunResult;
use crate::world::World;
use crate::world::quat_of;
use serde_json::{Value, json};
use std::collections::BTreeMap;

/// The subset of Foxglove's `foxglove.SceneUpdate` JSON schema that this file uses.
pub const SCENE_SCHEMA: &str = r##"{"title":"foxglove.SceneUpdate","type":"object","properties":{"deletions":{"type":"array","items":{"type":"object"}},"entities":{"type":"array","items":{"type":"object","properties":{"timestamp":{"$ref":"#/$defs/time"},"frame_id":{"type":"string"},"id":{"type":"string"},"lifetime":{"$ref":"#/$defs/duration"},"frame_locked":{"type":"boolean"},"metadata":{"type":"array"},"arrows":{"type":"array"},"cubes":{"type":"array","items":{"$ref":"#/$defs/primitive"}},"spheres":{"type":"array","items":{"$ref":"#/$defs/primitive"}},"cylinders":{"type":"array"},"lines":{"type":"array","items":{"type":"object","properties":{"type":{"type":"integer","description":"0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},"pose":{"$ref":"#/$defs/pose"},"thickness":{"type":"number"},"scale_invariant":{"type":"boolean"},"points":{"type":"array","items":{"$ref":"#/$defs/vector3"}},"color":{"$ref":"#/$defs/color"},"colors":{"type":"array"},"indices":{"type":"array"}}}},"triangles":{"type":"array"},"texts":{"type":"array"},"models":{"type":"array"}}}}},"$defs":{"time":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"duration":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"vector3":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"quaternion":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}},"pose":{"type":"object","properties":{"position":{"$ref":"#/$defs/vector3"},"orientation":{"$ref":"#/$defs/quaternion"}}},"color":{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}}},"primitive":{"type":"object","properties":{"pose":{"$ref":"#/$defs/pose"},"size":{"$ref":"#/$defs/vector3"},"color":{"$ref":"#/$defs/color"}}}}}"##;

/// The JSON schema of `/state`.
pub const STATE_SCHEMA: &str = r#"{"title":"quadpulley.State","type":"object","properties":{"t_s":{"type":"number"},"load_position_m":{"type":"array","items":{"type":"number"}},"load_velocity_mps":{"type":"array","items":{"type":"number"}},"quadrotor_position_m":{"type":"array","items":{"type":"number"}},"cable_length_m":{"type":"number"},"attitude_rad":{"type":"array","items":{"type":"number"},"description":"roll, pitch, yaw"},"inputs":{"type":"object"},"clearance_m":{"type":"object"},"planner_step_ms":{"type":"number"}}}"#;

fn v3(p: [f64; 3]) -> Value {
    json!({"x": p[0], "y": p[1], "z": p[2]})
}

/// The log time of simulated time `t` of run `r` (ns since the Unix epoch).
pub fn log_time(r: &RunResult, t: f64) -> u64 {
    r.started_unix_ns + (t.max(0.0) * 1e9).round() as u64
}

fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn pose(p: [f64; 3], q: [f64; 4]) -> Value {
    json!({"position": v3(p), "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}})
}

fn colour(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

const IDENTITY: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

/// The `/scene` message of sample `i`.
pub fn scene(world: &World, r: &RunResult, i: usize) -> Value {
    let s = &r.samples[i];
    let x = &s.x;
    let stamp = time(log_time(r, s.t));
    let entity = |id: &str, extra: Value| {
        // every field, as the current foxglove-sdk schema requires: the empty arrays too
        let mut e = json!({"timestamp": stamp, "frame_id": "world", "id": id,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
            "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [],
            "triangles": [], "texts": [], "models": []});
        if let (Value::Object(m), Value::Object(x)) = (&mut e, extra) {
            m.extend(x);
        }
        e
    };
    let plates: Vec<Value> = world
        .plates
        .iter()
        .map(|p| {
            let h = p.half_extents();
            json!({"pose": pose(p.center(s.t), IDENTITY),
                "size": v3([2.0 * h[0], 2.0 * h[1], 2.0 * h[2]]),
                "color": colour(0.35, 0.35, 0.35, 0.6)})
        })
        .collect();
    let q = quadrotor_position(x);
    let rot = rotation(&[x[idx::PHI], x[idx::PHI + 1], x[idx::PHI + 2]]);
    let qq = quat_of(&rot);
    let load = [x[0], x[1], x[2]];
    let d = 2.0 * world.spec.vehicle.load_radius;
    let line = |pts: Vec<[f64; 3]>, c: Value, w: f64| {
        json!({"type": 0, "pose": pose([0.0; 3], IDENTITY), "thickness": w,
            "scale_invariant": false, "points": pts.into_iter().map(v3).collect::<Vec<_>>(),
            "color": c, "colors": [], "indices": []})
    };
    // the collisions going on at this time: a ball where each body met its plate, labelled
    let active: Vec<&crate::sim::audit::Collision> = r
        .collisions
        .iter()
        .filter(|c| c.start_s <= s.t + 1e-9 && s.t <= c.start_s + c.duration_s + 1e-9)
        .collect();
    let marks: Vec<Value> = active
        .iter()
        .map(|c| {
            json!({"pose": pose(c.at_obstacle, IDENTITY), "size": v3([0.04, 0.04, 0.04]),
                "color": colour(1.0, 0.55, 0.0, 0.9)})
        })
        .collect();
    let labels: Vec<Value> = active
        .iter()
        .map(|c| {
            let at = c.at_obstacle;
            json!({"pose": pose([at[0], at[1], at[2] + 0.06], IDENTITY), "billboard": true,
                "font_size": 14.0, "scale_invariant": true, "color": colour(1.0, 0.55, 0.0, 1.0),
                "text": format!("{} in {}: {:.0} mm deep at the deepest", c.body, c.obstacle,
                    1000.0 * c.max_penetration_m)})
        })
        .collect();
    json!({"deletions": [], "entities": [
        entity("plates", json!({"cubes": plates})),
        entity("collisions", json!({"spheres": marks, "texts": labels})),
        entity("vehicle", json!({
            "cubes": [{"pose": pose(q, [qq.x, qq.y, qq.z, qq.w]),
                "size": v3(world.spec.vehicle.body_size), "color": colour(0.84, 0.15, 0.16, 0.9)}],
            "spheres": [{"pose": pose(load, IDENTITY), "size": v3([d, d, d]),
                "color": colour(0.12, 0.31, 0.85, 0.9)}],
            "lines": [line(vec![load, q], colour(0.1, 0.1, 0.1, 1.0), 0.01)],
        })),
        entity("plan", json!({"lines": [
            line(s.plan.iter().map(|n| n[0]).collect(), colour(0.12, 0.31, 0.85, 0.6), 0.01),
            line(s.plan.iter().map(|n| n[1]).collect(), colour(0.84, 0.15, 0.16, 0.6), 0.01),
        ]})),
    ]})
}

/// The `/state` message of sample `i`.
pub fn state(r: &RunResult, i: usize) -> Value {
    let s = &r.samples[i];
    let x = &s.x;
    let c = |k: usize| {
        let v = s.body_clearance_m[k];
        if v.is_finite() { json!(v) } else { Value::Null }
    };
    json!({
        "t_s": s.t,
        "load_position_m": [x[0], x[1], x[2]],
        "load_velocity_mps": [x[idx::V_L], x[idx::V_L + 1], x[idx::V_L + 2]],
        "quadrotor_position_m": quadrotor_position(x),
        "cable_length_m": x[idx::L],
        "attitude_rad": [x[idx::PHI], x[idx::PHI + 1], x[idx::PHI + 2]],
        "inputs": {"thrust_n": s.u[0], "moment_x_nm": s.u[1], "moment_y_nm": s.u[2],
            "moment_z_nm": s.u[3], "winch_torque_nm": s.u[4]},
        "clearance_m": {"quadrotor": c(0), "cable": c(1), "load": c(2)},
        "planner_step_ms": s.info.time_ms,
    })
}

/// The whole run as MCAP bytes.
pub fn write(world: &World, r: &RunResult) -> Result<Vec<u8>, String> {
    let e = |e: mcap::McapError| format!("mcap: {e}");
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library(format!("quadpulley {}", env!("CARGO_PKG_VERSION")))
            .create(&mut buf)
            .map_err(e)?;
        let scene_schema = w
            .add_schema(
                "foxglove.SceneUpdate",
                "jsonschema",
                SCENE_SCHEMA.as_bytes(),
            )
            .map_err(e)?;
        let state_schema = w
            .add_schema("quadpulley.State", "jsonschema", STATE_SCHEMA.as_bytes())
            .map_err(e)?;
        let meta = BTreeMap::new();
        let scene_ch = w
            .add_channel(scene_schema, "/scene", "json", &meta)
            .map_err(e)?;
        let state_ch = w
            .add_channel(state_schema, "/state", "json", &meta)
            .map_err(e)?;
        let mut md = BTreeMap::new();
        md.insert("world".to_string(), world.spec.name.clone());
        md.insert("seed".to_string(), world.spec.simulation.seed.to_string());
        md.insert("start_unix_ns".to_string(), r.started_unix_ns.to_string());
        md.insert(
            "versions".to_string(),
            crate::provenance::versions().to_string(),
        );
        md.insert("world_toml".to_string(), world.resolved_toml());
        w.write_metadata(&mcap::records::Metadata {
            name: "quadpulley".into(),
            metadata: md,
        })
        .map_err(e)?;
        for i in 0..r.samples.len() {
            let ns = log_time(r, r.samples[i].t);
            for (ch, msg) in [(scene_ch, scene(world, r, i)), (state_ch, state(r, i))] {
                let bytes = serde_json::to_vec(&msg).map_err(|x| x.to_string())?;
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: ch,
                        sequence: i as u32,
                        log_time: ns,
                        publish_time: ns,
                    },
                    &bytes,
                )
                .map_err(e)?;
            }
        }
        w.finish().map_err(e)?;
    }
    Ok(buf.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_are_json() {
        for s in [SCENE_SCHEMA, STATE_SCHEMA] {
            let v: Value = serde_json::from_str(s).unwrap();
            assert!(v["title"].is_string());
        }
    }
}
