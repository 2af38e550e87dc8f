"""Pink and mink on the collision-tracking scenario of ``benchmarks/diffik_collision.py``.

Run by that benchmark in the interpreter that has ``pin-pink`` and ``mink`` (their own venv,
e.g. ``/work/venvs/pinkmink``): ``python _diffik_peers.py in.json out.json``. It imports
neither optik nor anything of it; the scenario (the chain-trimmed URDF with the fingers
fixed, the checked pairs, the obstacles, the targets, the gains and limits) comes in the JSON,
and each peer's closed-loop joint trajectory and per-step times go out: the benchmark checks
the trajectories itself (coal, through optik's ``robot.distances``).

- **Pink**: ``Configuration(model, data, q, collision_model, collision_data)`` with every
  checked pair (self pairs and link/obstacle pairs, obstacles as anchored geometry objects)
  in the Pinocchio ``GeometryModel``; one ``SelfCollisionBarrier`` over all of them (Pink
  reads every pair in its geometry model: the self pairs and the body/obstacle pairs alike),
  ``d_min = margin``, ``gain = g / dt`` (Pink's barrier is the continuous ``h_dot >= -gain
  h`` on the step ``dq``: ``g`` the fraction per step) and no safe-displacement cost (it
  would change the QP); a step is ``configuration.update(q)`` (FK and every distance) +
  ``solve_ik``.
- **mink**: the same URDF through MuJoCo (``fusestatic`` off, visuals dropped), the
  obstacles added as world geoms; ``CollisionAvoidanceLimit`` over the same geom pairs with
  ``gain = g``, ``minimum_distance_from_collisions = margin``,
  ``collision_detection_distance = influence``; a step is ``configuration.update(q)`` +
  ``solve_ik``.

Both with DAQP, the frame task (position and orientation cost 1, per-step gain), a posture
task (cost ``posture``), position limits (gain ``limit_gain``), velocity limits, Tikhonov
``1e-12``.
"""

from __future__ import annotations

import json
import sys
import time
import traceback

import numpy as np


def _pose(a: list) -> np.ndarray:
    return np.asarray(a, dtype=float).reshape(4, 4)


def run_pink(p: dict) -> dict:
    import coal
    import pinocchio as pin
    from pink import Configuration, solve_ik
    from pink.barriers import SelfCollisionBarrier
    from pink.limits import ConfigurationLimit, VelocityLimit
    from pink.tasks import FrameTask, PostureTask

    model = pin.buildModelFromXML(p["urdf"])
    geom = pin.buildGeomFromUrdfString(model, p["urdf"], pin.GeometryType.COLLISION)
    data = model.createData()
    by_link: dict[str, list[int]] = {}
    for i, go in enumerate(geom.geometryObjects):
        by_link.setdefault(model.frames[go.parentFrame].name, []).append(i)
    obstacles = []
    for o in p["scene"]:
        T = _pose(o["pose"])
        if o["kind"] == "plane":
            shape = coal.Halfspace(np.asarray(o["normal"], float), float(o["offset"]))
            T = np.eye(4)
        elif o["kind"] == "box":
            shape = coal.Box(*o["size"])
        elif o["kind"] == "sphere":
            shape = coal.Sphere(o["radius"])
        elif o["kind"] == "capsule":
            shape = coal.Capsule(o["radius"], o["length"])
        else:
            shape = coal.Cylinder(o["radius"], o["length"])
        go = pin.GeometryObject(o["name"], 0, 0, pin.SE3(T[:3, :3], T[:3, 3]), shape)
        obstacles.append(geom.addGeometryObject(go))
    for a, b in p["self_pairs"]:
        for i in by_link[a]:
            for j in by_link[b]:
                geom.addCollisionPair(pin.CollisionPair(i, j))
    for o, gid in zip(p["scene"], obstacles, strict=True):
        for link in p["links"]:
            if link not in o["allow"]:
                for i in by_link[link]:
                    geom.addCollisionPair(pin.CollisionPair(i, gid))
    gdata = pin.GeometryData(geom)
    n_pairs = len(geom.collisionPairs)
    dt = p["dt"]
    q = np.array(p["q0"], dtype=float)
    cfg = Configuration(model, data, q, collision_model=geom, collision_data=gdata)
    frame = FrameTask(p["frame"], position_cost=1.0, orientation_cost=1.0,
                      gain=p["frame_gain"])
    posture = PostureTask(cost=p["posture"])
    posture.set_target(q.copy())
    limits = [ConfigurationLimit(model, config_limit_gain=p["limit_gain"]),
              VelocityLimit(model)]
    barrier = SelfCollisionBarrier(n_collision_pairs=n_pairs, gain=p["gain"] / dt,
                                   safe_displacement_gain=0.0, d_min=p["margin"])
    qs, times = [q.copy()], []
    for T in p["targets"]:
        frame.set_target(pin.SE3(_pose(T)[:3, :3], _pose(T)[:3, 3]))
        t0 = time.perf_counter()
        cfg.update(q)
        v = solve_ik(cfg, [frame, posture], dt, solver="daqp", damping=1e-12, limits=limits,
                     barriers=[barrier], safety_break=False)
        times.append(time.perf_counter() - t0)
        q = q + dt * v
        qs.append(q.copy())
    return {"q": np.array(qs).tolist(), "times": times, "pairs": n_pairs,
            "note": f"SelfCollisionBarrier over all {n_pairs} geometry pairs"}


def _mujoco_model(p: dict):  # the MjModel (mujoco is imported here, not at the top)
    import mujoco

    text = p["urdf"].replace(
        "<robot name=\"panda\">",
        "<robot name=\"panda\"><mujoco><compiler discardvisual=\"true\" "
        "fusestatic=\"false\" balanceinertia=\"true\"/></mujoco>", 1)
    spec = mujoco.MjSpec.from_string(text)
    # the tool frame (MuJoCo fuses the links fixed to link 7 into it): a site there
    T = _pose(p["tip_in_parent"])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, T[:3, :3].flatten())
    site = spec.body(p["tip_parent"]).add_site()
    site.name, site.pos, site.quat = "tool", T[:3, 3], quat
    for o in p["scene"]:
        T = _pose(o["pose"])
        g = spec.worldbody.add_geom()
        g.name = o["name"]
        if o["kind"] == "plane":
            n = np.asarray(o["normal"], float)
            z = np.array([0.0, 0.0, 1.0])
            ax = np.cross(z, n)
            s, c = np.linalg.norm(ax), float(z @ n)
            ang = np.arctan2(s, c)
            ax = ax / s if s > 1e-12 else np.array([1.0, 0.0, 0.0])
            g.type = mujoco.mjtGeom.mjGEOM_PLANE
            g.size = [0.0, 0.0, 0.05]
            g.pos = n * float(o["offset"])
            g.quat = [np.cos(ang / 2), *(np.sin(ang / 2) * ax)]
            continue
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, T[:3, :3].flatten())
        g.pos = T[:3, 3]
        g.quat = quat
        if o["kind"] == "box":
            g.type = mujoco.mjtGeom.mjGEOM_BOX
            g.size = 0.5 * np.asarray(o["size"], float)
        elif o["kind"] == "sphere":
            g.type = mujoco.mjtGeom.mjGEOM_SPHERE
            g.size = [o["radius"], 0.0, 0.0]
        else:
            g.type = (mujoco.mjtGeom.mjGEOM_CAPSULE if o["kind"] == "capsule"
                      else mujoco.mjtGeom.mjGEOM_CYLINDER)
            g.size = [o["radius"], 0.5 * o["length"], 0.0]
    return spec.compile()


def _match_geoms(model, p: dict) -> dict[str, list[int]]:
    """Each link's MuJoCo geoms, found by where they are at ``q0`` (MuJoCo fuses the links
    fixed to each other, and the root into the world): the geom of the same type and
    radius at the position of each of the link's shapes (``p["shapes"]``)."""
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:] = p["q0"]
    mujoco.mj_kinematics(model, data)
    types = {"sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
             "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
             "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE, "box": mujoco.mjtGeom.mjGEOM_BOX}
    obstacles = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, o["name"])
                 for o in p["scene"]}
    free = [g for g in range(model.ngeom) if g not in obstacles]
    out: dict[str, list[int]] = {link: [] for link in p["links"]}
    worst = [0.0, 0.0, 0.0]  # centre [m], half-length [m], axis angle [rad]
    for link, kind, x, y, z, r, half, *axis in p["shapes"]:
        best, gap = None, 1e-5
        for g in free:
            if model.geom_type[g] != types[kind] or abs(model.geom_size[g][0] - r) > 1e-9:
                continue
            e = float(np.linalg.norm(data.geom_xpos[g] - [x, y, z]))
            if e < gap:
                best, gap = g, e
        if best is None:
            raise RuntimeError(f"no MuJoCo geom for the {kind} of {link} at {[x, y, z]}")
        free.remove(best)
        out[link].append(best)
        worst[0] = max(worst[0], gap)
        if kind in ("cylinder", "capsule"):
            worst[1] = max(worst[1], abs(float(model.geom_size[best][1]) - half))
            ax = data.geom_xmat[best].reshape(3, 3)[:, 2]
            worst[2] = max(worst[2], float(np.arccos(min(1.0, abs(float(ax @ axis))))))
    out["_worst"] = worst  # type: ignore[assignment]
    return out


def run_mink(p: dict) -> dict:
    import mink
    import mujoco

    model = _mujoco_model(p)
    geoms_of = _match_geoms(model, p)
    worst = geoms_of.pop("_worst")
    pairs = [(geoms_of[a], geoms_of[b]) for a, b in p["self_pairs"]]
    named = [(a, b) for a, b in p["self_pairs"]]
    for o in p["scene"]:
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, o["name"])
        for link in p["links"]:
            if link not in o["allow"]:
                pairs.append((geoms_of[link], [gid]))
                named.append((link, o["name"]))
    dt = p["dt"]
    q = np.array(p["q0"], dtype=float)
    cfg = mink.Configuration(model, q.copy())
    frame = mink.FrameTask("tool", "site", position_cost=1.0, orientation_cost=1.0,
                           gain=p["frame_gain"])
    posture = mink.PostureTask(model, cost=p["posture"])
    posture.set_target(q.copy())
    vmax = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j): float(v)
            for j, v in zip(range(model.njnt), p["vmax"], strict=True)}
    collision = mink.CollisionAvoidanceLimit(
        model, pairs, gain=p["gain"], minimum_distance_from_collisions=p["margin"],
        collision_detection_distance=p["influence"])
    limits = [mink.ConfigurationLimit(model, gain=p["limit_gain"]),
              mink.VelocityLimit(model, vmax), collision]
    qs, times = [q.copy()], []
    for T in p["targets"]:
        frame.set_target(mink.SE3.from_matrix(_pose(T)))
        t0 = time.perf_counter()
        cfg.update(q)
        v = mink.solve_ik(cfg, [frame, posture], dt, solver="daqp", damping=1e-12,
                          limits=limits)
        times.append(time.perf_counter() - t0)
        q = q + dt * v
        qs.append(q.copy())
    # the geom pairs asked for that mink's filter (weld, parent-child) leaves out, by body pair
    kept = {tuple(x) for x in collision.geom_id_pairs}
    dropped = {}
    for (ga, gb), nm in zip(pairs, named, strict=True):
        n = sum((min(a, b), max(a, b)) not in kept for a in ga for b in gb)
        if n:
            dropped[" - ".join(nm)] = n
    asked = sum(len(ga) * len(gb) for ga, gb in pairs)
    geometry = (f"{sum(map(len, geoms_of.values()))} geoms matched to optik's shapes by type "
                f"and radius (centres within {worst[0]:.1e} m, half-lengths within "
                f"{worst[1]:.1e} m, axes within {worst[2]:.1e} rad at q0); "
                f"{asked - len(kept)} of the {asked} geom pairs asked for left out by mink's "
                f"weld/parent filter: {dropped or 'none'}")
    return {"q": np.array(qs).tolist(), "times": times, "pairs": collision.max_num_contacts,
            "note": f"CollisionAvoidanceLimit over {collision.max_num_contacts} geom pairs",
            "geometry": geometry}


def main() -> None:
    src, dst = sys.argv[1], sys.argv[2]
    with open(src) as f:
        p = json.load(f)
    out = {}
    for peer, fn in (("mink", run_mink), ("pink", run_pink)):
        if peer not in p["peers"]:
            continue
        try:
            out[peer] = fn(p)
        except Exception as exc:  # reported, the other peer still runs
            out[peer] = {"error": f"{type(exc).__name__}: {exc}",
                         "trace": traceback.format_exc()[-2000:]}
    with open(dst, "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
