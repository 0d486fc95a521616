"""Pinocchio 4.1.0 (PyPI `pin`) as the reference for nerve's spatial model: for a URDF and
a tip link, N random states and what Pinocchio computes at each, as one JSON document.

usage: pinocchio_dump.py URDF TIP N SEED

Per state: q (pin.randomConfiguration within the URDF's limits), dq and tau uniform in
[-2, 2] and [-10, 10]; M (crba, symmetrised), C (computeCoriolisMatrix), G
(computeGeneralizedGravity), h = C dq + G (nonLinearEffects), ddq (aba), the tip's pose
(oMf: translation, rotation), its Jacobian in LOCAL_WORLD_ALIGNED (linear rows dp/dq,
angular rows w) and dJ dq, its classical acceleration at ddq = 0 in the same frame.
"joints" names q's coordinates in Pinocchio's order (one per joint: the URDFs used here
have no continuous joint, whose q Pinocchio writes as cos and sin).
"""

import json
import sys

import numpy as np
import pinocchio as pin


def main():
    urdf, tip, n, seed = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    model = pin.buildModelFromUrdf(urdf)
    if model.nq != model.nv:
        sys.exit(f"{urdf}: nq {model.nq} != nv {model.nv} (a continuous joint)")
    data = model.createData()
    frame = model.getFrameId(tip)
    if frame >= model.nframes:
        sys.exit(f"{urdf}: no frame {tip}")
    rng = np.random.default_rng(seed)
    pin.seed(seed)
    samples = []
    for _ in range(n):
        q = pin.randomConfiguration(model)
        dq = rng.uniform(-2, 2, model.nv)
        tau = rng.uniform(-10, 10, model.nv)
        s = {"q": q, "dq": dq, "tau": tau}
        s["M"] = pin.crba(model, data, q).copy()
        s["C"] = pin.computeCoriolisMatrix(model, data, q, dq).copy()
        s["G"] = pin.computeGeneralizedGravity(model, data, q).copy()
        s["h"] = pin.nonLinearEffects(model, data, q, dq).copy()
        s["ddq"] = pin.aba(model, data, q, dq, tau).copy()
        s["J"] = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED).copy()
        pin.forwardKinematics(model, data, q, dq, np.zeros(model.nv))
        pin.updateFramePlacements(model, data)
        s["dJdq"] = pin.getFrameClassicalAcceleration(
            model, data, frame, pin.LOCAL_WORLD_ALIGNED
        ).vector.copy()
        s["p"] = data.oMf[frame].translation.copy()
        s["R"] = data.oMf[frame].rotation.copy()
        samples.append({k: np.asarray(v).tolist() for k, v in s.items()})
    json.dump(
        {
            "joints": list(model.names)[1:],
            "gravity": model.gravity.linear.tolist(),
            "samples": samples,
        },
        sys.stdout,
    )


if __name__ == "__main__":
    main()
