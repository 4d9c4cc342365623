"""The warp engine's own kernels around mjw.step, one module (one compile): the designs' values
scattered into the batched fields, the springs' weight-carrying rest lengths at each world's
qpos0, the spin command and the controlled dampers' schedule from the profile and the step
counter, the drum angle wrapped, and the measures accumulated during the run (or the sensors
recorded, where a full trajectory is asked for). Imported only when Warp is installed
(twin.sim.warp_engine checks first). The layouts the host shares with them (profile parameters,
sensor slots, signals, reductions) are twin.sim.warp_layout's."""

import warp as wp

from twin.sim import warp_layout as L

wp.set_module_options({"enable_backward": False})  # forward only: half the compile

mat66d = wp.types.matrix(shape=(6, 6), dtype=wp.float64)
mat68d = wp.types.matrix(shape=(6, 8), dtype=wp.float64)
vec6d = wp.types.vector(length=6, dtype=wp.float64)
vec8d = wp.types.vector(length=8, dtype=wp.float64)


# -- designs into the batched fields ---------------------------------------------------------------------------
@wp.kernel
def scatter(values: wp.array2d(dtype=wp.float32), n: int, offs: wp.array(dtype=wp.int32),
            cols: wp.array(dtype=wp.int32), out: wp.array2d(dtype=wp.float32)):
    """World w's entries of one batched field (a flat view) from its design's values (worlds past
    the batch's n repeat the last design)."""
    w, i = wp.tid()
    src = wp.min(w, n - 1)
    out[w, offs[i]] = values[src, cols[i]]


@wp.func
def _jacp(cdof: wp.spatial_vector, com: wp.vec3, point: wp.vec3d) -> wp.vec3d:
    """The translational Jacobian column of a DOF at a point (MuJoCo's mj_jac, float64)."""
    ang = wp.spatial_top(cdof)
    lin = wp.spatial_bottom(cdof)
    off = point - wp.vec3d(wp.float64(com[0]), wp.float64(com[1]), wp.float64(com[2]))
    a = wp.vec3d(wp.float64(ang[0]), wp.float64(ang[1]), wp.float64(ang[2]))
    return wp.vec3d(wp.float64(lin[0]), wp.float64(lin[1]), wp.float64(lin[2])) + wp.cross(a, off)


@wp.func
def _d(v: wp.vec3) -> wp.vec3d:
    return wp.vec3d(wp.float64(v[0]), wp.float64(v[1]), wp.float64(v[2]))


@wp.kernel
def carry(body_mass: wp.array2d(dtype=wp.float32), xipos: wp.array2d(dtype=wp.vec3),
          xpos: wp.array2d(dtype=wp.vec3), xquat: wp.array2d(dtype=wp.quat),
          subtree_com: wp.array2d(dtype=wp.vec3), cdof: wp.array2d(dtype=wp.spatial_vector),
          body_rootid: wp.array(dtype=wp.int32), body_isdofancestor: wp.array2d(dtype=wp.int32),
          ten_J: wp.array2d(dtype=wp.float32), ten_J_rowadr: wp.array(dtype=wp.int32),
          ten_J_rownnz: wp.array(dtype=wp.int32), ten_J_colind: wp.array(dtype=wp.int32),
          ten_length: wp.array2d(dtype=wp.float32), tendon_stiffness: wp.array2d(dtype=wp.float32),
          M: wp.array2d(dtype=wp.float32),
          group: wp.array(dtype=wp.int32), unbalance: int, drum: int, dofs: wp.array(dtype=wp.int32),
          elements: wp.array(dtype=wp.int32), auto_tendons: wp.array(dtype=wp.int32), drum_diag: int,
          gravity: wp.vec3d, weight: int,
          lengthspring: wp.array2d(dtype=wp.vec2), inertia: wp.array(dtype=wp.float64),
          fault: wp.array2d(dtype=wp.float64)):
    """At each world's qpos0 (kinematics, tendons and the mass matrix there, as set_const leaves
    them): the drum's spin inertia (the mass matrix's diagonal), the rest length of every tendon
    drawn at its qpos0 length, and with weight != 0 the springs' rest lengths that carry the group's
    weight (twin.model.statics.weight_tensions: T = diag(k) A^T pinv(A diag(k) A^T) g, linear springs).
    fault[w]: (what, which, value): 1 the springs cannot hold the weight (residual), 2 a rest length
    would be <= 0 (the element, the length)."""
    w = wp.tid()
    inertia[w] = wp.float64(M[w, drum_diag])
    for i in range(auto_tendons.shape[0]):
        t = auto_tendons[i]
        ln = ten_length[w, t]
        lengthspring[w % lengthspring.shape[0], t] = wp.vec2(ln, ln)
    if weight == 0:
        return
    nd = dofs.shape[0]
    ne = elements.shape[0]
    # the group's weight as a generalised force on the tub's DOFs, the unbalance on the drum axis
    g = vec6d()
    axis_point = _d(xpos[w, drum])
    dq = xquat[w, drum]  # MuJoCo's (w, x, y, z): the drum body's y axis in the world
    qw, qx, qy, qz = wp.float64(dq[0]), wp.float64(dq[1]), wp.float64(dq[2]), wp.float64(dq[3])
    axis = wp.vec3d(wp.float64(2.0) * (qx * qy - qw * qz), wp.float64(1.0) - wp.float64(2.0) * (qx * qx + qz * qz),
                    wp.float64(2.0) * (qy * qz + qw * qx))
    for gi in range(group.shape[0]):
        b = group[gi]
        mass = wp.float64(body_mass[w % body_mass.shape[0], b])
        if mass == wp.float64(0.0):
            continue
        point = _d(xipos[w, b])
        if b == unbalance:
            point = axis_point + axis * wp.dot(axis, point - axis_point)
        for j in range(nd):
            dof = dofs[j]
            if body_isdofancestor[b, dof] != 0:
                g[j] = g[j] + mass * wp.dot(_jacp(cdof[w, dof], subtree_com[w, body_rootid[b]], point), gravity)
    # A (DOFs x springs): the springs' tendon Jacobian on the tub's DOFs
    A = mat66d()
    A2 = mat68d()
    k = vec8d()
    for e in range(ne):
        t = elements[e]
        k[e] = wp.float64(tendon_stiffness[w % tendon_stiffness.shape[0], t])
        if k[e] > wp.float64(0.0):
            for a in range(ten_J_rownnz[t]):
                col = ten_J_colind[ten_J_rowadr[t] + a]
                for j in range(nd):
                    if dofs[j] == col:
                        A2[j, e] = wp.float64(ten_J[w, ten_J_rowadr[t] + a])
    for i in range(nd):  # K = A diag(k) A^T
        for j in range(nd):
            s = wp.float64(0.0)
            for e in range(ne):
                if k[e] > wp.float64(0.0):
                    s = s + A2[i, e] * k[e] * A2[j, e]
            A[i, j] = s
    # pinv(K) by Jacobi's eigenvalue method (K symmetric positive semi-definite, at most 6 x 6)
    V = mat66d()
    for i in range(6):
        V[i, i] = wp.float64(1.0)
    for sweep in range(30):
        off = wp.float64(0.0)
        for p in range(nd):
            for q in range(p + 1, nd):
                off = off + A[p, q] * A[p, q]
        if off == wp.float64(0.0):
            break
        for p in range(nd):
            for q in range(p + 1, nd):
                if A[p, q] != wp.float64(0.0):
                    theta = (A[q, q] - A[p, p]) / (wp.float64(2.0) * A[p, q])
                    sgn = wp.float64(1.0)
                    if theta < wp.float64(0.0):
                        sgn = wp.float64(-1.0)
                    tj = sgn / (wp.abs(theta) + wp.sqrt(theta * theta + wp.float64(1.0)))
                    c = wp.float64(1.0) / wp.sqrt(tj * tj + wp.float64(1.0))
                    s = tj * c
                    for r in range(nd):
                        arp = A[r, p]
                        arq = A[r, q]
                        A[r, p] = c * arp - s * arq
                        A[r, q] = s * arp + c * arq
                    for r in range(nd):
                        apr = A[p, r]
                        aqr = A[q, r]
                        A[p, r] = c * apr - s * aqr
                        A[q, r] = s * apr + c * aqr
                    for r in range(nd):
                        vrp = V[r, p]
                        vrq = V[r, q]
                        V[r, p] = c * vrp - s * vrq
                        V[r, q] = s * vrp + c * vrq
    top = wp.float64(0.0)
    for i in range(nd):
        top = wp.max(top, wp.abs(A[i, i]))
    y = vec6d()  # pinv(K) g, singular values below 1e-12 of the largest cut
    for i in range(nd):
        lam = A[i, i]
        if wp.abs(lam) > wp.float64(1e-12) * top:
            proj = wp.float64(0.0)
            for j in range(nd):
                proj = proj + V[j, i] * g[j]
            for j in range(nd):
                y[j] = y[j] + V[j, i] * proj / lam
    scale = wp.float64(1.0)
    for j in range(nd):
        scale = wp.max(scale, wp.abs(g[j]) + wp.float64(1.0))
    for j in range(nd):  # the springs must hold the weight: A T = g
        s = wp.float64(0.0)
        for e in range(ne):
            if k[e] > wp.float64(0.0):
                tension = wp.float64(0.0)
                for i in range(nd):
                    tension = tension + A2[i, e] * y[i]
                s = s + A2[j, e] * k[e] * tension
        if wp.abs(s - g[j]) > wp.float64(1e-6) * scale:
            fault[w, 0] = wp.float64(1.0)
            fault[w, 2] = wp.abs(s - g[j])
    for e in range(ne):
        if k[e] > wp.float64(0.0):
            t = elements[e]
            tension = wp.float64(0.0)
            for i in range(nd):
                tension = tension + A2[i, e] * y[i]
            tension = k[e] * tension
            length = wp.float64(lengthspring[w % lengthspring.shape[0], t][1])
            rest = length - tension / k[e]
            if not (rest > wp.float64(0.0)):
                fault[w, 0] = wp.float64(2.0)
                fault[w, 1] = wp.float64(e)
                fault[w, 2] = rest
            lengthspring[w % lengthspring.shape[0], t] = wp.vec2(wp.float32(rest), wp.float32(rest))


# -- the spin command and the controlled dampers' schedule -------------------------------------------------------
@wp.func
def _expm1n(x: wp.float64) -> wp.float64:
    """-expm1(-x) = 1 - exp(-x), accurate for small x."""
    if x < wp.float64(1e-5):
        return x - x * x / wp.float64(2.0) + x * x * x / wp.float64(6.0)
    return wp.float64(1.0) - wp.exp(-x)


@wp.func
def _up(p: wp.array2d(dtype=wp.float64), w: int, t: wp.float64) -> wp.vec2d:
    """The run-up command and its derivative (SpinProfile._up, _dup)."""
    n = p[w, L.P_N]
    tau = p[w, L.P_TAU]
    tt = wp.max(t, wp.float64(0.0))
    if p[w, L.P_PLATEAU] == wp.float64(0.0):
        return wp.vec2d(n * _expm1n(tt / tau), n / tau * wp.exp(-tt / tau))
    pl = p[w, L.P_PLATEAU_W]
    end = p[w, L.P_PLATEAU_S]
    w_end = p[w, L.P_W_END]
    if tt < end:
        return wp.vec2d(pl * _expm1n(tt / tau), pl / tau * wp.exp(-tt / tau))
    return wp.vec2d(w_end + (n - w_end) * _expm1n((tt - end) / tau), (n - w_end) / tau * wp.exp(-(tt - end) / tau))


@wp.func
def omega(p: wp.array2d(dtype=wp.float64), table: wp.array2d(dtype=wp.float64), w: int, t: wp.float64) -> wp.vec2d:
    """SpinProfile.omega and .domega of world w's profile at time t (rad/s, rad/s^2)."""
    kind = int(p[w, L.P_KIND])
    if kind == L.KIND_TABLE:
        a = int(p[w, L.P_TABLE_AT])
        cnt = int(p[w, L.P_TABLE_N])
        if t <= table[a, 0]:
            slope0 = wp.float64(0.0)
            if t >= table[a, 0]:
                slope0 = (table[a + 1, 1] - table[a, 1]) / (table[a + 1, 0] - table[a, 0]) * wp.float64(L.RPM_D)
            return wp.vec2d(table[a, 1] * wp.float64(L.RPM_D), slope0)
        if t >= table[a + cnt - 1, 0]:
            return wp.vec2d(table[a + cnt - 1, 1] * wp.float64(L.RPM_D), wp.float64(0.0))
        i = a
        while table[i + 1, 0] <= t:
            i = i + 1
        t0 = table[i, 0]
        t1 = table[i + 1, 0]
        r0 = table[i, 1]
        r1 = table[i + 1, 1]
        value = r0 + (t - t0) * (r1 - r0) / (t1 - t0)
        return wp.vec2d(value * wp.float64(L.RPM_D), (r1 - r0) / (t1 - t0) * wp.float64(L.RPM_D))
    up = _up(p, w, t)
    if kind == L.KIND_RAMP or t < p[w, L.P_DOWN_AT]:
        return up
    wd = p[w, L.P_W_DOWN]
    td = p[w, L.P_TAU_DOWN]
    e = wp.exp(-wp.max(t - p[w, L.P_DOWN_AT], wp.float64(0.0)) / td)
    return wp.vec2d(wd * e, -wd / td * e)


@wp.kernel
def control(step: wp.array(dtype=wp.int32), dt: wp.float64, profile: wp.array2d(dtype=wp.float64),
            table: wp.array2d(dtype=wp.float64), inertia: wp.array(dtype=wp.float64), gear: wp.float64,
            kv: wp.float64, spin: int, schedule: wp.array2d(dtype=wp.float64), dampers: wp.array(dtype=wp.int32),
            ctrl: wp.array2d(dtype=wp.float32)):
    """World w's controls for this step: the spin servo's command with the inertia feed-forward at
    the step's middle (twin.sim.rollout.spin_control), and each controlled damper's share of the
    step its schedule is on (twin.sim.control.schedule_command: on_rpm <= |omega| <= off_rpm at
    SUBSAMPLES points)."""
    w = wp.tid()
    k = wp.float64(step[0])
    wm = omega(profile, table, w, (k + wp.float64(0.5)) * dt)
    ctrl[w, spin] = wp.float32(gear * wm[0] + inertia[w] * wm[1] / (gear * kv))
    if dampers.shape[0] > 0:
        on = wp.float64(0.0)
        for j in range(L.SUBSAMPLES):
            frac = (wp.float64(j) + wp.float64(0.5)) / wp.float64(L.SUBSAMPLES)
            rpm = wp.abs(omega(profile, table, w, (k + frac) * dt)[0]) / wp.float64(L.RPM_D)
            if rpm >= schedule[w, 0] and rpm <= schedule[w, 1]:
                on = on + wp.float64(1.0)
        for i in range(dampers.shape[0]):
            ctrl[w, dampers[i]] = wp.float32(on / wp.float64(L.SUBSAMPLES))


# -- after each step ----------------------------------------------------------------------------------------------
@wp.kernel
def wrap(drum: int, on: int, huge: float, qpos: wp.array2d(dtype=wp.float32), qvel: wp.array2d(dtype=wp.float32),
         turns: wp.array(dtype=wp.int32), bad: wp.array(dtype=wp.int32)):
    """The drum angle wrapped into [0, 2 pi) with its whole turns counted (float32 resolves a
    growing angle ever worse); a world whose state is non-finite or beyond `huge` marked bad."""
    w = wp.tid()
    a = qpos[w, drum]
    n = wp.floor(a / wp.TAU)
    if on != 0 and wp.isfinite(n):
        qpos[w, drum] = a - n * wp.TAU
        turns[w] = turns[w] + int(n)
    for i in range(qpos.shape[1]):
        if not (wp.abs(qpos[w, i]) <= huge):
            bad[w] = 1
    for i in range(qvel.shape[1]):
        if not (wp.abs(qvel[w, i]) <= huge):
            bad[w] = 1


@wp.kernel
def record(step: wp.array(dtype=wp.int32), sensordata: wp.array2d(dtype=wp.float32), turns: wp.array(dtype=wp.int32),
           hist: wp.array3d(dtype=wp.float32), turns_hist: wp.array2d(dtype=wp.int32)):
    """The step's sensors (taken at its start, as mj_step's) into the history, with the drum's
    whole turns so far (before this step's wrap)."""
    w = wp.tid()
    k = step[0]
    for j in range(sensordata.shape[1]):
        hist[w, k, j] = sensordata[w, j]
    turns_hist[w, k] = turns[w]


@wp.kernel
def tick(step: wp.array(dtype=wp.int32)):
    step[0] = step[0] + 1


# -- the measures, accumulated -------------------------------------------------------------------------------------
@wp.func
def _vec(s: wp.array2d(dtype=wp.float32), w: int, a: int) -> wp.vec3d:
    return wp.vec3d(wp.float64(s[w, a]), wp.float64(s[w, a + 1]), wp.float64(s[w, a + 2]))


@wp.func
def _quat(s: wp.array2d(dtype=wp.float32), w: int, a: int) -> wp.vec4d:
    return wp.vec4d(wp.float64(s[w, a]), wp.float64(s[w, a + 1]), wp.float64(s[w, a + 2]), wp.float64(s[w, a + 3]))


@wp.func
def _qmul(a: wp.vec4d, b: wp.vec4d) -> wp.vec4d:
    av = wp.vec3d(a[1], a[2], a[3])
    bv = wp.vec3d(b[1], b[2], b[3])
    v = a[0] * bv + b[0] * av + wp.cross(av, bv)
    return wp.vec4d(a[0] * b[0] - wp.dot(av, bv), v[0], v[1], v[2])


@wp.func
def _conj(q: wp.vec4d) -> wp.vec4d:
    return wp.vec4d(q[0], -q[1], -q[2], -q[3])


@wp.func
def _rot(q: wp.vec4d, v: wp.vec3d) -> wp.vec3d:
    """v turned by the unit quaternion q (twin.sim.forces.rotate)."""
    u = wp.vec3d(q[1], q[2], q[3])
    t = wp.float64(2.0) * wp.cross(u, v)
    return v + q[0] * t + wp.cross(u, t)


@wp.func
def _rotvec(q0: wp.vec4d, q: wp.vec4d) -> wp.vec3d:
    """The rotation vector (rad) of q relative to q0 (twin.core.metrics.rotation_vectors)."""
    w0 = q0[0]
    v0 = wp.vec3d(-q0[1], -q0[2], -q0[3])
    v = wp.vec3d(q[1], q[2], q[3])
    rw = w0 * q[0] - wp.dot(v, v0)
    rv = w0 * v + q[0] * v0 + wp.cross(v0, v)
    if rw < wp.float64(0.0):
        rv = -rv
    n = wp.length(rv)
    if n > wp.float64(0.0):
        return rv * (wp.float64(2.0) * wp.atan2(n, wp.abs(rw)) / n)
    return rv * wp.float64(2.0)


@wp.kernel
def measure(step: wp.array(dtype=wp.int32), dt: wp.float64, sensordata: wp.array2d(dtype=wp.float32),
            adr: wp.array(dtype=wp.int32), group: wp.array2d(dtype=wp.int32), feet: wp.array2d(dtype=wp.int32),
            foot_radius: wp.array(dtype=wp.float64), body_mass: wp.array2d(dtype=wp.float32),
            body_inertia: wp.array2d(dtype=wp.vec3), body_iquat: wp.array2d(dtype=wp.quat),
            gravity: wp.vec3d, params: wp.array2d(dtype=wp.float64), profile: wp.array2d(dtype=wp.float64),
            table: wp.array2d(dtype=wp.float64),
            red_signal: wp.array(dtype=wp.int32), red_kind: wp.array(dtype=wp.int32),
            red_sign: wp.array(dtype=wp.float64), red_from: wp.array(dtype=wp.int32), red_to: wp.array(dtype=wp.int32),
            red_stride: wp.array(dtype=wp.int32),
            first: wp.array2d(dtype=wp.float64), sig: wp.array2d(dtype=wp.float64), acc: wp.array3d(dtype=wp.float64),
            bad: wp.array(dtype=wp.int32)):
    """After a step: the signals the measures read, from its sensors (as twin.sim.trajectories and
    twin.core.metrics derive them), and every reduction of them (twin.sim.warp_layout) updated.
    first: the values at step 0 the signals are taken relative to."""
    w = wp.tid()
    k = step[0]
    for j in range(sensordata.shape[1]):
        if not wp.isfinite(sensordata[w, j]):
            bad[w] = 1
    nb = group.shape[0]
    mm = body_mass.shape[0]
    # the tub relative to the cabinet, in its frame, from where it started
    pos = _vec(sensordata, w, adr[L.A_TUB_POS])
    if adr[L.A_CAB_POS] >= 0:
        pos = pos - _vec(sensordata, w, adr[L.A_CAB_POS])
    if adr[L.A_CAB_QUAT] >= 0:
        pos = _rot(_conj(_quat(sensordata, w, adr[L.A_CAB_QUAT])), pos)
    if k == 0:
        for i in range(3):
            first[w, L.F_POS + i] = pos[i]
    rel = pos - wp.vec3d(first[w, L.F_POS], first[w, L.F_POS + 1], first[w, L.F_POS + 2])
    sig[w, L.S_X] = rel[0]
    sig[w, L.S_Z] = rel[2]
    sig[w, L.S_RADIAL] = wp.sqrt(rel[0] * rel[0] + rel[2] * rel[2])
    sig[w, L.S_EXCURSION] = wp.max(wp.abs(rel[0]), wp.max(wp.abs(rel[1]), wp.abs(rel[2])))
    # the group's dynamic force on the cabinet (twin.sim.forces.cabinet_force) and the stepping margin
    total = wp.vec3d()
    group_mass = wp.float64(0.0)
    for b in range(nb):
        m = wp.float64(body_mass[w % mm, group[b, 0]])
        group_mass = group_mass + m
        if m != wp.float64(0.0):
            total = total + m * _vec(sensordata, w, group[b, 1])
    f3 = -total - group_mass * gravity
    sig[w, L.S_MARGIN] = (-f3[2] + params[w, L.P_MACHINE_MASS] * wp.float64(L.GRAVITY_D)) * params[w, L.P_FRICTION] - wp.abs(f3[0])
    sig[w, L.S_FX] = wp.abs(f3[0])
    sig[w, L.S_FZ] = wp.abs(f3[2])
    spin = wp.float64(sensordata[w, adr[L.A_DRUM_SPEED]])
    sig[w, L.S_SPIN] = spin
    sig[w, L.S_ABS_SPIN] = wp.abs(spin)
    sig[w, L.S_SPIN_ERROR] = wp.abs(spin - omega(profile, table, w, wp.float64(k) * dt)[0])
    # the tub's rotations in its cabinet (twin.core.metrics.extra_metrics)
    if adr[L.A_TUB_QUAT] >= 0:
        q = _quat(sensordata, w, adr[L.A_TUB_QUAT])
        if adr[L.A_CAB_QUAT] >= 0:
            q = _qmul(_conj(_quat(sensordata, w, adr[L.A_CAB_QUAT])), q)
        if k == 0:
            for i in range(4):
                first[w, L.F_TUB_QUAT + i] = q[i]
        q0 = wp.vec4d(first[w, L.F_TUB_QUAT], first[w, L.F_TUB_QUAT + 1], first[w, L.F_TUB_QUAT + 2],
                      first[w, L.F_TUB_QUAT + 3])
        rv = _rotvec(q0, q)
        sig[w, L.S_ROCK] = rv[0]
        sig[w, L.S_ABS_ROCK] = wp.abs(rv[0])
        sig[w, L.S_ABS_ROLL] = wp.abs(rv[1])
        sig[w, L.S_ABS_YAW] = wp.abs(rv[2])
        rq = _qmul(_conj(q0), q)
        yy = wp.float64(1.0) - wp.float64(2.0) * (rq[1] * rq[1] + rq[3] * rq[3])
        sig[w, L.S_TILT] = wp.acos(wp.clamp(yy, wp.float64(-1.0), wp.float64(1.0)))
    for e in range(2):  # the tub's front and rear points
        a = adr[L.A_FRONT + e]
        if a >= 0:
            p = _vec(sensordata, w, a)
            if k == 0:
                for i in range(3):
                    first[w, L.F_FRONT + 3 * e + i] = p[i]
            d = p - wp.vec3d(first[w, L.F_FRONT + 3 * e], first[w, L.F_FRONT + 3 * e + 1], first[w, L.F_FRONT + 3 * e + 2])
            sig[w, L.S_FRONT_X + 3 * e] = d[0]
            sig[w, L.S_FRONT_Z + 3 * e] = d[2]
            sig[w, L.S_FRONT_RADIAL + 3 * e] = wp.sqrt(d[0] * d[0] + d[2] * d[2])
    nf = feet.shape[0]
    # a cabinet on its feet: slide, lift, yaw, each foot's normal force
    if adr[L.A_CAB_POS] >= 0:
        c = _vec(sensordata, w, adr[L.A_CAB_POS])
        if k == 0:
            for i in range(3):
                first[w, L.F_CAB_POS + i] = c[i]
        dx = c[0] - first[w, L.F_CAB_POS]
        dy = c[1] - first[w, L.F_CAB_POS + 1]
        sig[w, L.S_SLIDE] = wp.sqrt(dx * dx + dy * dy)
        lift = c[2] - first[w, L.F_CAB_POS + 2]
        if nf > 0:
            lift = wp.float64(-1e300)
            for f in range(nf):
                z = wp.float64(sensordata[w, feet[f, 0] + 2])
                if k == 0:
                    first[w, L.F_FOOT_Z + f] = z
                lift = wp.max(lift, z - first[w, L.F_FOOT_Z + f])
        sig[w, L.S_LIFT] = lift
        if adr[L.A_CAB_QUAT] >= 0:
            q = _quat(sensordata, w, adr[L.A_CAB_QUAT])
            if k == 0:
                for i in range(4):
                    first[w, L.F_CAB_QUAT + i] = q[i]
            rw = first[w, L.F_CAB_QUAT]
            rvv = wp.vec3d(-first[w, L.F_CAB_QUAT + 1], -first[w, L.F_CAB_QUAT + 2], -first[w, L.F_CAB_QUAT + 3])
            v = wp.vec3d(q[1], q[2], q[3])
            r_w = rw * q[0] - wp.dot(v, rvv)
            rvec = rw * v + q[0] * rvv + wp.cross(rvv, v)
            x0 = wp.float64(1.0) - wp.float64(2.0) * (rvec[1] * rvec[1] + rvec[2] * rvec[2])
            x1 = wp.float64(2.0) * (rvec[0] * rvec[1] + r_w * rvec[2])
            sig[w, L.S_ABS_CAB_YAW] = wp.abs(wp.atan2(x1, x0))
        for f in range(nf):
            if feet[f, 1] >= 0:
                sig[w, L.S_TOUCH + f] = wp.float64(sensordata[w, feet[f, 1]])
    # the 3D stepping criteria (twin.core.criteria) of a cabinet held on its feet
    if nf > 0 and adr[L.A_CAB_COM] >= 0:
        centre = wp.vec3d()
        for f in range(nf):
            centre = centre + _vec(sensordata, w, feet[f, 0]) - wp.vec3d(wp.float64(0.0), wp.float64(0.0), foot_radius[f])
        centre = centre / wp.float64(nf)
        force = wp.vec3d()
        moment = wp.vec3d()
        for b in range(nb):
            bid = group[b, 0]
            m = wp.float64(body_mass[w % mm, bid])
            if m == wp.float64(0.0):
                continue
            s = _vec(sensordata, w, group[b, 1])
            x = _vec(sensordata, w, group[b, 2])
            qb = _quat(sensordata, w, group[b, 3])
            om = _vec(sensordata, w, group[b, 4])
            al = _vec(sensordata, w, group[b, 5])
            iv = body_inertia[w % body_inertia.shape[0], bid]
            iq = body_iquat[w % body_iquat.shape[0], bid]
            inert = wp.vec3d(wp.float64(iv[0]), wp.float64(iv[1]), wp.float64(iv[2]))
            # MJWarp keeps MuJoCo's (w, x, y, z) order in its quaternions
            frame = _qmul(qb, wp.vec4d(wp.float64(iq[0]), wp.float64(iq[1]), wp.float64(iq[2]), wp.float64(iq[3])))
            cj = _conj(frame)
            iw = _rot(frame, wp.cw_mul(inert, _rot(cj, om)))
            dl = _rot(frame, wp.cw_mul(inert, _rot(cj, al))) + wp.cross(om, iw)
            force = force + m * s
            moment = moment + wp.cross(x - centre, m * s) + dl
        force = -force
        moment = -moment
        wgt = params[w, L.P_CABINET_MASS] * gravity
        lf = force + wgt
        lm = moment + wp.cross(_vec(sensordata, w, adr[L.A_CAB_COM]) - centre, wgt)
        aat = wp.mat33d()
        for f in range(nf):
            p = _vec(sensordata, w, feet[f, 0])
            fx = p[0] - centre[0]
            fy = p[1] - centre[1]
            row = wp.vec3d(wp.float64(1.0), fy, -fx)
            aat = aat + wp.outer(row, row)
            if k == 0:
                first[w, L.F_ARM] = wp.max(first[w, L.F_ARM], wp.sqrt(fx * fx + fy * fy))
        lam = wp.inverse(aat) * wp.vec3d(-lf[2], -lm[0], -lm[1])
        total_n = wp.float64(0.0)
        held = wp.float64(0.0)
        least = wp.float64(1e300)
        for f in range(nf):
            p = _vec(sensordata, w, feet[f, 0])
            fx = p[0] - centre[0]
            fy = p[1] - centre[1]
            nrm = lam[0] + fy * lam[1] - fx * lam[2]
            total_n = total_n + nrm
            held = held + wp.max(nrm, wp.float64(0.0)) * wp.sqrt(fx * fx + fy * fy)
            least = wp.min(least, nrm)
        fc = params[w, L.P_FRICTION]
        sig[w, L.S_TRANSLATIONAL] = fc * total_n - wp.sqrt(lf[0] * lf[0] + lf[1] * lf[1])
        sig[w, L.S_ROTATIONAL] = fc * held - wp.abs(lm[2])
        sig[w, L.S_LIFT_MARGIN] = least
    # the reductions
    for r in range(red_signal.shape[0]):
        if k < red_from[r] or k > red_to[r] or k % red_stride[r] != 0:
            continue
        y = red_sign[r] * sig[w, red_signal[r]]
        kind = red_kind[r]
        cnt = acc[w, r, L.R_COUNT]
        if kind == L.RED_PEAK or kind == L.RED_MAX:
            if cnt == wp.float64(0.0) or y > acc[w, r, L.R_BEST]:
                acc[w, r, L.R_HAS_PREV] = wp.float64(0.0)
                if cnt > wp.float64(0.0):
                    acc[w, r, L.R_PREV] = acc[w, r, L.R_LAST]
                    acc[w, r, L.R_HAS_PREV] = wp.float64(1.0)
                acc[w, r, L.R_BEST] = y
                acc[w, r, L.R_PENDING] = wp.float64(1.0)
            elif acc[w, r, L.R_PENDING] != wp.float64(0.0):
                acc[w, r, L.R_NEXT] = y
                acc[w, r, L.R_PENDING] = wp.float64(0.0)
        elif kind == L.RED_SUM:
            acc[w, r, L.R_BEST] = acc[w, r, L.R_BEST] + y
        elif kind == L.RED_LAST:
            acc[w, r, L.R_BEST] = y
        elif acc[w, r, L.R_PENDING] == wp.float64(0.0) and y >= params[w, L.P_SPIN_UP_LEVEL]:  # a first crossing
            acc[w, r, L.R_PENDING] = wp.float64(1.0)
            acc[w, r, L.R_BEST] = wp.float64(k)
            acc[w, r, L.R_HAS_PREV] = cnt
            acc[w, r, L.R_PREV] = acc[w, r, L.R_LAST]
            acc[w, r, L.R_NEXT] = y
        acc[w, r, L.R_LAST] = y
        acc[w, r, L.R_COUNT] = cnt + wp.float64(1.0)


@wp.kernel
def finish(red_kind: wp.array(dtype=wp.int32), red_sign: wp.array(dtype=wp.float64), acc: wp.array3d(dtype=wp.float64),
           out: wp.array2d(dtype=wp.float64)):
    """Each reduction's value: a peak refined by the parabola through the samples around it where it
    has both (twin.core.metrics.peak), an extreme, a sum, a last value, or a crossing's (step,
    value before, value at) in three columns."""
    w, r = wp.tid()
    kind = red_kind[r]
    best = acc[w, r, L.R_BEST]
    if kind == L.RED_PEAK:
        v = best
        if acc[w, r, L.R_HAS_PREV] != wp.float64(0.0) and acc[w, r, L.R_PENDING] == wp.float64(0.0):
            a = acc[w, r, L.R_PREV]
            c = acc[w, r, L.R_NEXT]
            den = a - wp.float64(2.0) * best + c
            if den < wp.float64(0.0):
                v = best - (a - c) * (a - c) / (wp.float64(8.0) * den)
        out[w, r] = red_sign[r] * v
    elif kind == L.RED_MAX:
        out[w, r] = red_sign[r] * best
    elif kind == L.RED_CROSS_STEP:
        out[w, r] = best if acc[w, r, L.R_PENDING] != wp.float64(0.0) else wp.float64(-1.0)
    elif kind == L.RED_CROSS_BEFORE:
        out[w, r] = acc[w, r, L.R_PREV]
    elif kind == L.RED_CROSS_AT:
        out[w, r] = acc[w, r, L.R_NEXT]
    else:
        out[w, r] = best
