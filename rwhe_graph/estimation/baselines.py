"""The paper's seven comparison methods, written from the descriptions of their papers.

Each is a function ``(camera_T_worlds, hand_T_bases) -> (world_T_base, camera_T_hand)``
for one camera (A_i and B_i as (4, 4) arrays; see problem.py for the frames).

Separable methods solve the rotations of ``R_A R_X = R_Z R_B`` first and then the
translations of ``R_A t_X + t_A = R_Z t_B + t_Z`` by linear least squares.

Quaternion methods need the quaternions of A_i and B_i with consistent signs
(``a x = z b`` holds only for one sign of b per stop).  Relative motions fix them:
``(A_j^-1 A_i) X = X (B_j^-1 B_i)`` rotates both sides by the same angle, so
their quaternions with positive scalar parts agree, which gives a first R_X, a
first R_Z, and from them the sign of each b_i.
"""

from __future__ import annotations

import numpy as np

from ..errors import CalibrationError
from ..graph.builders import Loop
from ..model.geometry import (
    average_poses,
    invert,
    make_pose,
    project_to_so3,
    quaternion_to_rotation,
    rotation_to_quaternion,
)
from .translations import solve_translations

# -- quaternion algebra (w, x, y, z) --------------------------------------------

def quat_left(p: np.ndarray) -> np.ndarray:
    """L(p) with L(p) q = p * q."""
    w, x, y, z = p
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


def quat_right(q: np.ndarray) -> np.ndarray:
    """R(q) with R(q) p = p * q."""
    w, x, y, z = q
    return np.array([[w, -x, -y, -z], [x, w, z, -y], [y, -z, w, x], [z, y, -x, w]])


def quat_mul(p, q):
    return quat_left(p) @ q


def quat_conj(q):
    return q * np.array([1.0, -1, -1, -1])


def _quat_left_many(p: np.ndarray) -> np.ndarray:
    """(m, 4, 4) L(p_k) of (m, 4) quaternions."""
    w, x, y, z = p.T
    return np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, -z, y], -1),
                     np.stack([y, z, w, -x], -1), np.stack([z, -y, x, w], -1)], 1)


def _quat_right_many(q: np.ndarray) -> np.ndarray:
    """(m, 4, 4) R(q_k) of (m, 4) quaternions."""
    w, x, y, z = q.T
    return np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, z, -y], -1),
                     np.stack([y, -z, w, x], -1), np.stack([z, y, -x, w], -1)], 1)


def _check(camera_T_worlds, hand_T_bases):
    if len(camera_T_worlds) != len(hand_T_bases) or len(camera_T_worlds) < 3:
        raise CalibrationError(f"baselines need at least 3 stops, got {len(camera_T_worlds)}")
    return np.asarray(camera_T_worlds, float), np.asarray(hand_T_bases, float)


def consistent_quaternions(camera_T_worlds, hand_T_bases, with_x=False):
    """Quaternions a_i, b_i of R_A, R_B with signs such that a_i x = z b_i can hold
    (and, ``with_x``, the relative-motion estimate x of R_X).

    Every pair of stops gives ``(L(c_ij) - R(d_ij)) x = 0`` with c_ij = a_j^* a_i and
    d_ij = b_j^* b_i, each sign-flipped to w >= 0; x is the eigenvector of the least
    eigenvalue of the pairs' summed 4x4 normal matrix.  That sum is formed in O(N) time
    and memory: with M_i = L(a_i) R(b_i)^T a pair contributes 2 I - s_ij (M_i^T M_j +
    M_j^T M_i), s_ij = sgn(a_i . a_j) sgn(b_i . b_j) (the two flips), and where s_ij =
    e_i e_j for per-stop signs e the pairs sum to N^2 I - S^T S, S = sum_i e_i M_i.  The
    pairs whose sign does not factor so (relative rotations near 180 degrees, where noise
    decides the flip) are found by sign products in blocks of stops and corrected one by
    one: the same matrix as summing every pair, without a pass per pair.
    """
    a = np.array([rotation_to_quaternion(m[:3, :3]) for m in camera_T_worlds])
    b = np.array([rotation_to_quaternion(m[:3, :3]) for m in hand_T_bases])
    x = np.linalg.eigh(_pair_normal(a, b))[1][:, 0]
    z = quat_mul(quat_mul(a[0], x), quat_conj(b[0]))
    for i in range(len(b)):
        if np.dot(quat_mul(a[i], x), quat_mul(z, b[i])) < 0:
            b[i] = -b[i]
    return (a, b, x) if with_x else (a, b)


def _sign(v: np.ndarray) -> np.ndarray:
    """The flip of a quaternion whose w is ``v``: -1 where v < 0, else 1."""
    return np.where(v < 0, -1.0, 1.0)


#: Stops per block of the pairwise sign check (bounds its (block, N) arrays).
PAIR_BLOCK = 512


def _pair_normal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """sum over stop pairs i < j of (L(c_ij) - R(d_ij))^T (L(c_ij) - R(d_ij)); see
    :func:`consistent_quaternions`."""
    n = len(a)
    M = _quat_left_many(a) @ _quat_right_many(b).transpose(0, 2, 1)
    # w of a_j^* a_i is a_i . a_j (and the same for b)
    e = _sign(a @ a[0]) * _sign(b @ b[0])
    S = np.einsum("k,kij->ij", e, M)
    cross = S.T @ S - np.einsum("kji,kjl->il", M, M)  # sum over i != j of e_i e_j M_i^T M_j
    normal = n * (n - 1) * np.eye(4) - cross
    for start in range(0, n, PAIR_BLOCK):
        rows = np.arange(start, min(start + PAIR_BLOCK, n))
        s = _sign(a[rows] @ a.T) * _sign(b[rows] @ b.T)
        wrong = (s != e[rows, None] * e[None, :]) & (np.arange(n)[None, :] > rows[:, None])
        i, j = np.nonzero(wrong)
        if i.size:
            i = rows[i]
            P = np.einsum("pki,pkj->ij", M[i] * e[i, None, None], M[j] * e[j, None, None])
            normal += 2 * (P + P.T)
    return normal


def separable_translations(camera_T_worlds, hand_T_bases, world_R_base, camera_R_hand):
    """Least squares for t_X, t_Z given the rotations (paper Eq. 3 / 8), one camera."""
    loops = [Loop(0, a, b) for a, b in zip(camera_T_worlds, hand_T_bases)]
    world_T_base, (camera_T_hand,) = solve_translations("c1", loops, 1, world_R_base,
                                                        [camera_R_hand], [1.0])
    return world_T_base, camera_T_hand


# -- the methods ---------------------------------------------------------------

def zhuang(camera_T_worlds, hand_T_bases):
    """Zhuang, Roth & Sudhakar 1994: a x = z b as a linear system in the quaternions,
    made inhomogeneous by fixing the scalar part of z to 1, then normalised."""
    A, B = _check(camera_T_worlds, hand_T_bases)
    a, b = consistent_quaternions(A, B)
    M = np.vstack([np.hstack([quat_left(ai), -quat_right(bi)]) for ai, bi in zip(a, b)])
    # Unknowns [x (4), z (4)] with z_w = 1; fall back to x_w = 1 when z_w is near 0.
    for fixed in (4, 0):
        keep = [k for k in range(8) if k != fixed]
        sol = np.linalg.lstsq(M[:, keep], -M[:, fixed], rcond=None)[0]
        v = np.insert(sol, fixed, 1.0)
        if np.all(np.isfinite(v)) and np.linalg.norm(v) < 1e6:
            break
    x, z = v[:4] / np.linalg.norm(v[:4]), v[4:] / np.linalg.norm(v[4:])
    return separable_translations(A, B, quaternion_to_rotation(x), quaternion_to_rotation(z))


def dornaika_horaud(camera_T_worlds, hand_T_bases):
    """Dornaika & Horaud 1998 closed form: minimise sum |a x - z b|^2 over unit x, z.

    For fixed x the best z is the normalised sum of a_i x b_i*, so x maximises
    |sum Q_i x| with Q_i = L(a_i) R(b_i*): the top eigenvector of (sum Q)^T (sum Q).
    """
    A, B = _check(camera_T_worlds, hand_T_bases)
    a, b = consistent_quaternions(A, B)
    Q = sum(quat_left(ai) @ quat_right(quat_conj(bi)) for ai, bi in zip(a, b))
    x = np.linalg.eigh(Q.T @ Q)[1][:, -1]
    z = Q @ x
    z /= np.linalg.norm(z)
    return separable_translations(A, B, quaternion_to_rotation(x), quaternion_to_rotation(z))


def dornaika_horaud_iterative(camera_T_worlds, hand_T_bases, iterations: int = 100,
                              penalty: float = 1e6):
    """Dornaika & Horaud 1998 iterative: rotation and translation together, X and Z as
    unit quaternions + translations, unit norm enforced by penalty terms, solved by
    Levenberg-Marquardt (numerical Jacobian) from the closed form."""
    A, B = _check(camera_T_worlds, hand_T_bases)
    x0, z0 = dornaika_horaud(A, B)
    scale = max(1.0, np.abs(A[:, :3, 3]).mean())  # keep rotation and translation comparable

    def unpack(p):
        return p[:4], p[4:7] * scale, p[7:11], p[11:14] * scale

    R_A, t_A, R_B, t_B = A[:, :3, :3], A[:, :3, 3], B[:, :3, :3], B[:, :3, 3]

    def residual(p):
        qx, tx, qz, tz = unpack(p)
        rx, rz = _quat_matrix(qx), _quat_matrix(qz)
        rotation = (R_A @ rx - rz @ R_B).reshape(-1, 9)
        translation = (R_A @ tx + t_A - t_B @ rz.T - tz) / scale
        # Per stop its 9 rotation then 3 translation entries, then the two penalties.
        return np.concatenate([np.hstack([rotation, translation]).ravel(),
                               np.sqrt(penalty) * np.array([1 - qx @ qx, 1 - qz @ qz])])

    p = np.concatenate([rotation_to_quaternion(x0[:3, :3]), x0[:3, 3] / scale,
                        rotation_to_quaternion(z0[:3, :3]), z0[:3, 3] / scale])
    p = _levenberg_marquardt(residual, p, iterations)
    qx, tx, qz, tz = unpack(p)
    return (make_pose(quaternion_to_rotation(qx), tx), make_pose(quaternion_to_rotation(qz), tz))


def _quat_matrix(q):
    """Rotation matrix of a not-necessarily-unit quaternion (scaled by |q|^2, no division)."""
    w, x, y, z = q
    return np.array([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])


def _levenberg_marquardt(residual, p, iterations, lam=1e-3):
    r = residual(p)
    cost = r @ r
    for _ in range(iterations):
        J = np.empty((len(r), len(p)))
        for k in range(len(p)):
            step = np.zeros(len(p))
            step[k] = 1e-7
            J[:, k] = (residual(p + step) - residual(p - step)) / 2e-7
        JtJ, Jtr = J.T @ J, J.T @ r
        while True:
            delta = np.linalg.solve(JtJ + lam * np.diag(np.diag(JtJ) + 1e-12), -Jtr)
            r_new = residual(p + delta)
            if r_new @ r_new < cost:
                p, r, lam = p + delta, r_new, lam / 10
                improvement = cost - r @ r
                cost = r @ r
                break
            lam *= 10
            if lam > 1e12:
                return p
        if improvement < 1e-15 * max(cost, 1e-300):
            break
    return p


def hirsh(camera_T_worlds, hand_T_bases, iterations: int = 2000, tolerance: float = 1e-12):
    """Hirsh, DeSouza & Kak 2001: alternate Z = mean(A_i X B_i^-1), X = mean(A_i^-1 Z B_i)
    until neither changes.  The alternation needs a start: the rotation of X from the
    relative motions (A_j^-1 A_i X = X B_j^-1 B_i), translation 0; from identity it
    settles in a 180-degree local minimum on random rotations."""
    A, B = _check(camera_T_worlds, hand_T_bases)
    _, _, x = consistent_quaternions(A, B, with_x=True)
    world_T_base = make_pose(quaternion_to_rotation(x), np.zeros(3))
    camera_T_hand = np.eye(4)
    # Batched over the stops: each iteration is a few (n, 4, 4) products, no Python loop.
    A_inv = np.array([invert(a) for a in A])
    B_inv = np.array([invert(b) for b in B])
    for _ in range(iterations):
        new_z = average_poses(A @ world_T_base @ B_inv)
        new_x = average_poses(A_inv @ new_z @ B)
        change = np.abs(new_x - world_T_base).max() + np.abs(new_z - camera_T_hand).max()
        world_T_base, camera_T_hand = new_x, new_z
        if change < tolerance * max(1.0, np.abs(A[:, :3, 3]).max()):
            break
    return world_T_base, camera_T_hand


def li_kronecker(camera_T_worlds, hand_T_bases):
    """Li, Wang & Wu 2010, Kronecker product: rotations and translations from one linear
    system (row-major vec: vec(R_A R_X) = (R_A kron I) vec R_X, vec(R_Z R_B) =
    (I kron R_B^T) vec R_Z), rotations then projected onto SO(3) by SVD."""
    A, B = _check(camera_T_worlds, hand_T_bases)
    rows, rhs = [], []
    eye = np.eye(3)
    for a, b in zip(A, B):
        top = np.zeros((9, 24))
        top[:, :9], top[:, 9:18] = np.kron(a[:3, :3], eye), -np.kron(eye, b[:3, :3].T)
        bottom = np.zeros((3, 24))
        bottom[:, 9:18] = np.kron(eye, b[:3, 3][None, :])
        bottom[:, 18:21], bottom[:, 21:24] = -a[:3, :3], eye
        rows += [top, bottom]
        rhs += [np.zeros(9), a[:3, 3]]
    v = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    return (make_pose(_to_rotation(v[:9].reshape(3, 3)), v[18:21]),
            make_pose(_to_rotation(v[9:18].reshape(3, 3)), v[21:24]))


def _to_rotation(m: np.ndarray) -> np.ndarray:
    return project_to_so3(m * np.sign(np.linalg.det(m)))


def li_dual_quaternion(camera_T_worlds, hand_T_bases):
    """Li, Wang & Wu 2010, dual quaternions: a^ x^ = z^ b^ is linear in the 16 dual
    quaternion entries of X and Z; the solution is lambda_1 v_1 + lambda_2 v_2 of the two
    least singular vectors.  The paper found the lambdas by Levenberg-Marquardt on the
    dual-quaternion constraints; here the orthogonality constraint is solved exactly
    (a quadratic, as in Daniilidis' hand-eye method) and the scale fixes |x| = 1."""
    A, B = _check(camera_T_worlds, hand_T_bases)
    a, b = consistent_quaternions(A, B)
    rows = []
    for ai, bi, Ai, Bi in zip(a, b, A, B):
        ad = 0.5 * quat_mul(np.r_[0.0, Ai[:3, 3]], ai)
        bd = 0.5 * quat_mul(np.r_[0.0, Bi[:3, 3]], bi)
        la, lad, rb, rbd = quat_left(ai), quat_left(ad), quat_right(bi), quat_right(bd)
        zero = np.zeros((4, 4))
        # unknowns [x, x', z, z']: real a x - z b = 0; dual a x' + a' x - z b' - z' b = 0
        rows.append(np.block([[la, zero, -rb, zero], [lad, la, -rbd, -rb]]))
    vt = np.linalg.svd(np.vstack(rows), full_matrices=False)[2]
    v1, v2 = vt[-1], vt[-2]
    # The null space is two-dimensional: (0, x, 0, z) with a x = z b solves the system
    # too. Orthogonality of real and dual parts, sum over X and Z, is a quadratic in
    # mu = lambda_1 / lambda_2; take the root with the larger real part.
    def dot(p, q):
        return p[:4] @ q[4:8] + p[8:12] @ q[12:]

    qa, qb, qc = dot(v1, v1), dot(v1, v2) + dot(v2, v1), dot(v2, v2)
    roots = np.roots([qa, qb, qc]) if abs(qa) > 1e-300 else np.array([-qc / qb])
    candidates = [np.real(mu) * v1 + v2 for mu in roots if abs(np.imag(mu)) < 1e-9] or [v1]
    v = max(candidates, key=lambda c: (c[:4] @ c[:4] + c[8:12] @ c[8:12])
            / (c @ c))
    x, xd, z, zd = v[:4], v[4:8], v[8:12], v[12:]
    sx, sz = np.linalg.norm(x), np.linalg.norm(z)
    x, xd, z, zd = x / sx, xd / sx, z / sz, zd / sz
    xd, zd = xd - (xd @ x) * x, zd - (zd @ z) * z

    def pose(real, dual):
        t = 2 * quat_mul(dual, quat_conj(real))[1:]
        return make_pose(quaternion_to_rotation(real), t)

    return pose(x, xd), pose(z, zd)


def shah(camera_T_worlds, hand_T_bases):
    """Shah 2013: K = sum R_B kron R_A maps vec R_X to n vec R_Z (column-major vec), so
    the top singular vectors of K give R_X and R_Z; translations by least squares."""
    A, B = _check(camera_T_worlds, hand_T_bases)
    # sum of kron(R_B, R_A): K[3i + k, 3j + l] = sum_n R_B[n, i, j] R_A[n, k, l]
    K = np.einsum("nij,nkl->ikjl", B[:, :3, :3], A[:, :3, :3]).reshape(9, 9)
    u, _, vt = np.linalg.svd(K)
    rx, rz = vt[0].reshape(3, 3).T, u[:, 0].reshape(3, 3).T
    # u and v flip together; each sign by its own determinant, as OpenCV's (they differ
    # only on data that fit no loop, where this keeps OpenCV's answer).
    dets = np.array([np.linalg.det(rx), np.linalg.det(rz)])
    signs = np.sign(dets)
    # OpenCV refuses below float's epsilon ("determinant(R) is null"); so does this.
    if not np.all(np.abs(dets) >= np.finfo(np.float32).eps):
        raise CalibrationError("shah: the rotations leave R_X or R_Z undetermined (singular"
                               " Kronecker vectors); add stops with varied rotations")
    return separable_translations(A, B, project_to_so3(signs[0] * rx),
                                  project_to_so3(signs[1] * rz))


BASELINES = {
    "zhuang": zhuang,
    "dornaika-horaud": dornaika_horaud,
    "dornaika-horaud-iterative": dornaika_horaud_iterative,
    "hirsh": hirsh,
    "li-dual-quaternion": li_dual_quaternion,
    "li-kronecker": li_kronecker,
    "shah": shah,
}
