"""Where the observationPair points lie along the track: jigsaw's parametrisation against one shared pointing.

jigsaw (``FunctionalTestJigsawCamSolveAll``) orients NAC-L and NAC-R each with its own cubic in two angles
(``cksolvedegree=3 twist=no``: the 3-1-3 Euler angles' first two, about J2000 Z and the node, not the twist
about the boresight), with no a priori sigma on them (``CAMERA_ANGLES_SIGMA`` and the rates default to none),
the free points' radii held (``radius=no``) and the 2 Fixed points held. This script linearises the 92
measures (as tangent-plane angles of the rays in each image's sensor frame, at the points the package's
adjustment gives: one strip, 4 fixes, per-line offsets, ``benchmarks/lro_nac_pair.py``) in

* jigsaw's unknowns: 2 angles x 4 polynomial coefficients per image, the 44 free points' east and north at
  their held heights, optionally an a priori sigma on the coefficients;
* the package's: one strip with 2 or 4 fixes (3 angles each, linear between fixes) shared by the two lines,
  plus a constant offset per CCD line, the same point unknowns,

and asks how far the free points move along the track (north) when their held heights change: by 1 km
everywhere, and by seeded random heights (standard deviation 1 km). The residuals the change leaves are in
pixels (10 microradians). A nonlinear cross-check runs the package with a strip per image, 4 fixes each,
the rotation about the boresight held (1e-4 degrees, as ``twist=no``) and the other two angles at 0.05
degrees a priori (and at 1 degree, where the package finds the design singular).

Usage: ``python benchmarks/lro_nac_along_track.py``
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
from lro_nac_pair import JIGSAW, NETWORK, adjust, import_pair
from scipy.optimize import least_squares

from ads40tri.io.block_files import read_block
from ads40tri.io.csm_observations import prepare_images
from ads40tri.io.isis_network import read_isis_network

DATA = NETWORK.parent
PIXEL_RAD = 1e-5                 # an NAC pixel, 7 um at 700 mm
IMAGE_SIGMA_RAD = 0.3 * PIXEL_RAD
SEED, DRAWS = 1, 20


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix of ``v``: ``skew(v) @ w == v x w``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class Linearised:
    """The 92 measures linearised at the adjusted points ``xyz`` (network order, body-fixed, m)."""

    def __init__(self, xyz: np.ndarray) -> None:
        net = read_isis_network(NETWORK)
        prepared = prepare_images([str(DATA / f"observationImage{s}.isd") for s in "LR"], ["L", "R"], True, True)
        models = [isd.model() for isd in prepared.isds]
        m = net.measures
        line, _ = m.csm_line_sample()
        self.image = np.array([0 if str(s).endswith("NACL") else 1 for s in m.serial_numbers])
        self.point = m.point_index
        self.free = np.flatnonzero(net.point_types != "Fixed")
        self.line_l = np.full(xyz.shape[0], np.nan)
        self.line_l[self.point[self.image == 0]] = line[self.image == 0]
        n = line.size
        t = np.array([float(models[j].line_scan_rate.time(line[k])) for k, j in enumerate(self.image)])
        t0, t1 = (float(models[0].line_scan_rate.time(v)) for v in (0.0, float(models[0].image_lines)))
        self.tau = (t - 0.5 * (t0 + t1)) / (0.5 * (t1 - t0))
        self.rot = np.zeros((n, 3, 3))
        pos = np.zeros((n, 3))
        for k in range(n):
            pos[k], self.rot[k] = models[self.image[k]].pose(line[k])
        self.d = np.einsum("kji,kj->ki", self.rot, xyz[self.point] - pos)       # sensor frame
        z = self.d[:, 2]
        self.jt = np.zeros((n, 2, 3))
        self.jt[:, 0, 0] = self.jt[:, 1, 1] = 1.0 / z
        self.jt[:, :, 2] = -self.d[:, :2] / z[:, None] ** 2
        c = xyz.mean(axis=0)
        lat, lon = np.arcsin(c[2] / np.linalg.norm(c)), np.arctan2(c[1], c[0])
        self.east = np.array([-np.sin(lon), np.cos(lon), 0.0])
        self.north = np.array([-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)])
        self.up = np.cross(self.east, self.north)
        isd = json.loads((DATA / "observationImageL.isd").read_text())["body_rotation"]
        q = np.array(isd["quaternions"][len(isd["quaternions"]) // 2])
        w, x, y, zq = q
        body_r_j2000 = np.array([[1 - 2 * (y * y + zq * zq), 2 * (x * y - w * zq), 2 * (x * zq + w * y)],
                                 [2 * (x * y + w * zq), 1 - 2 * (x * x + zq * zq), 2 * (y * zq - w * x)],
                                 [2 * (x * zq - w * y), 2 * (y * zq + w * x), 1 - 2 * (x * x + y * y)]])
        pole = np.array([0.0, -np.cos(np.radians(66.5)), np.sin(np.radians(66.5))])   # the Moon's pole, J2000
        # J2000 Z in the body frame, whichever of the matrix and its transpose the quaternion gives
        self.j2000_z = body_r_j2000[2] if abs(body_r_j2000[:, 2] @ pole) > abs(body_r_j2000[2] @ pole) \
            else body_r_j2000[:, 2]

    def rotation_rows(self, k: int) -> np.ndarray:
        """Tangent angles (2,) per rotation (3,) of the sensor frame of measure ``k``."""
        return self.jt[k] @ skew(self.d[k])

    def design(self, fixes: int | None) -> tuple[np.ndarray, int]:
        """Rows 2 per measure (rad); columns the orientation unknowns, then east and north of each free point (m).
        ``fixes`` None: jigsaw's cubic in 2 angles per image; else that many shared fixes plus offsets."""
        n, nf = self.image.size, self.free.size
        n_or = 16 if fixes is None else 3 * fixes + 4
        a = np.zeros((2 * n, n_or + 2 * nf))
        col = {p: n_or + 2 * i for i, p in enumerate(self.free)}
        nodes = None if fixes is None else np.linspace(-1.0, 1.0, fixes)
        for k in range(n):
            rows, j, g = slice(2 * k, 2 * k + 2), self.image[k], self.rotation_rows(k)
            if fixes is None:
                b = self.rot[k][:, 2]
                node = np.cross(self.j2000_z, b)
                axes = [self.rot[k].T @ self.j2000_z, self.rot[k].T @ (node / np.linalg.norm(node))]
                for ax, axis in enumerate(axes):
                    for deg in range(4):
                        a[rows, 8 * j + 4 * ax + deg] = self.tau[k] ** deg * (g @ axis)
            else:
                for f in range(fixes):
                    a[rows, 3 * f:3 * f + 3] += np.interp(self.tau[k], nodes, np.eye(fixes)[f]) * g
                a[rows, 3 * fixes + 2 * j:3 * fixes + 2 * j + 2] = g[:, :2]
            if self.point[k] in col:
                for ax, v in enumerate((self.east, self.north)):
                    a[rows, col[self.point[k]] + ax] = self.jt[k] @ (self.rot[k].T @ v)
        return a, n_or

    def height_response(self, a: np.ndarray, n_or: int, dh_m: np.ndarray, sigma_deg: float | None = None
                        ) -> tuple[np.ndarray, np.ndarray, float]:
        """North and east moves (m) of the free points and the residual RMS (px) the height change leaves."""
        rhs = np.zeros(a.shape[0])
        free = set(self.free.tolist())
        for k in range(self.image.size):
            if self.point[k] in free:
                rhs[2 * k:2 * k + 2] = self.jt[k] @ (self.rot[k].T @ self.up) * dh_m[self.point[k]]
        lhs, b = a / IMAGE_SIGMA_RAD, -rhs / IMAGE_SIGMA_RAD
        if sigma_deg is not None:
            prior = np.zeros((n_or, a.shape[1]))
            prior[:, :n_or] = np.eye(n_or) / np.radians(sigma_deg)
            lhs, b = np.vstack([lhs, prior]), np.r_[b, np.zeros(n_or)]
        x = np.linalg.lstsq(lhs, b, rcond=None)[0]
        r = ((a @ x + rhs) / PIXEL_RAD).reshape(-1, 2)
        return x[n_or + 1::2], x[n_or::2], float(np.sqrt(np.mean(np.sum(r ** 2, axis=1))))


def adjusted_points(root: Path) -> np.ndarray:
    """The package's adjusted points (one strip, 4 fixes, per-line offsets), body-fixed m, network order."""
    pair = import_pair(root / "pair")
    adjust(pair, 4, True)
    pts = np.genfromtxt(root / "pair_4_offsets" / "points.csv", delimiter=",", names=True, dtype=None,
                        encoding="utf-8")
    xyz = read_block(pair).frame.local_to_ecef(np.stack([pts["x"], pts["y"], pts["z"]], axis=1))
    order = {pid: i for i, pid in enumerate(pts["point_id"])}
    return xyz[[order[p] for p in read_isis_network(NETWORK).point_ids]]


def package_cross_check(root: Path, lin: Linearised, sigma_deg: float) -> str:
    """A strip per image, 4 fixes, twist held, ``sigma_deg`` on the other angles: the free points' north move
    when their held heights rise by 1 km."""
    xyz = []
    for dh in (0.0, 1000.0):
        f = root / f"per_image_{sigma_deg:g}_{dh:.0f}"
        import_pair(f, ("--separate-images",))
        data = json.loads((f / "block.json").read_text())
        data["stochastic"]["imu_sigma_deg"] = [sigma_deg, sigma_deg, 1e-4]
        (f / "block.json").write_text(json.dumps(data))
        rows = (f / "control_points.csv").read_text().splitlines()
        out = [rows[0]]
        for r in rows[1:]:
            c = r.split(",")
            if c[-1] == "vertical":
                c[3] = f"{float(c[3]) + dh:.4f}"
            out.append(",".join(c))
        (f / "control_points.csv").write_text("\n".join(out) + "\n")
        try:
            adjust(f, 4, False)
        except RuntimeError as e:
            return f"attitude sigma {sigma_deg:g} deg (twist 1e-4): {str(e).splitlines()[-1][:90]}"
        pts = np.genfromtxt(root / f"{f.name}_4" / "points.csv", delimiter=",", names=True, dtype=None,
                            encoding="utf-8")
        xyz.append(read_block(f).frame.local_to_ecef(np.stack([pts["x"], pts["y"], pts["z"]], axis=1)))
        shutil.rmtree(f)
    dn = (xyz[1] - xyz[0]) @ lin.north
    return (f"attitude sigma {sig(sigma_deg)} (twist 1e-4 deg), heights +1 km: points move north by "
            f"{dn.mean():.1f} m on average ({dn.min():.1f} to {dn.max():.1f} m)")


def statistics(xyz_km: np.ndarray) -> np.ndarray:
    """Mean, standard deviation (n - 1), minimum and maximum of X, Y, Z (3, 4), km."""
    return np.array([[v.mean(), v.std(ddof=1), v.min(), v.max()] for v in xyz_km.T])


def fit_heights(lin: Linearised, xyz: np.ndarray) -> list[str]:
    """Smooth changes of the held heights (constant, + a ramp, + a square in NAC-L's line) whose linearised
    effect in jigsaw's parametrisation brings the package's point statistics nearest jigsaw's (least squares
    over the 12 figures); what is left of the X, Y, Z means' differences."""
    a, n_or = lin.design(None)
    target = np.array([JIGSAW[axis] for axis in "XYZ"])
    u = (lin.line_l - np.nanmin(lin.line_l)) / np.ptp(lin.line_l[np.isfinite(lin.line_l)])
    out = [f"ours less jigsaw, X, Y, Z means: {' '.join(f'{v:+.3f}' for v in (statistics(xyz / 1e3) - target)[:, 0])} km"]
    for name, basis in (("constant", [np.ones_like(u)]), ("constant + ramp", [np.ones_like(u), u]),
                        ("constant + ramp + square", [np.ones_like(u), u, u * u])):
        moves = []
        for b in basis:
            dn, de, _ = lin.height_response(a, n_or, 1000.0 * b)
            d = np.zeros_like(xyz)
            d[lin.free] = np.outer(de, lin.east) + np.outer(dn, lin.north) + np.outer(1000.0 * b[lin.free], lin.up)
            moves.append(d / 1e3)
        def moved(p: np.ndarray, moves: list = moves) -> np.ndarray:
            return xyz / 1e3 + sum(pi * m for pi, m in zip(p, moves))
        fit = least_squares(lambda p: (statistics(moved(p)) - target).ravel(), np.zeros(len(basis)))
        dh = 1000.0 * sum(pi * b for pi, b in zip(fit.x, basis))[lin.free]
        left = (statistics(moved(fit.x)) - target)[:, 0]
        out.append(f"{name}: heights {dh.min():+.0f} to {dh.max():+.0f} m; X, Y, Z means then less jigsaw's: "
                   + " ".join(f"{v:+.3f}" for v in left) + " km")
    return out


def sig(s: float | None) -> str:
    """A pointing prior for the table."""
    return "none" if s is None else f"{s:g} deg"


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        xyz = adjusted_points(root)
        lin = Linearised(xyz)
        print("observationPair: the 44 free points' north move (m) when their held heights change\n")
        print("| unknowns | pointing prior | heights +1 km: north mean (min, max) | east mean | residual rms (px) "
              f"| random heights, sd 1 km ({DRAWS} draws): mean of abs(north mean) | residual rms (px) |")
        print("|" + " --- |" * 7)
        rng = np.random.default_rng(SEED)
        draws = [rng.normal(0.0, 1000.0, lin.line_l.size) for _ in range(DRAWS)]
        runs = [(None, s) for s in (None, 50.0, 5.0, 0.5, 0.05)] + [(2, None), (4, None)]
        for fixes, s in runs:
            a, n_or = lin.design(fixes)
            dn, de, rms = lin.height_response(a, n_or, np.full(lin.line_l.size, 1000.0), s)
            rnd = [lin.height_response(a, n_or, d, s) for d in draws]
            name = "cubic in 2 angles per image (jigsaw)" if fixes is None else \
                f"one strip, {fixes} fixes, per-line offsets"
            print(f"| {name} | {sig(s)} | {dn.mean():.1f} ({dn.min():.1f}, {dn.max():.1f}) | {de.mean():.1f} | "
                  f"{rms:.3f} | {np.mean([abs(r[0].mean()) for r in rnd]):.1f} | "
                  f"{np.mean([r[2] for r in rnd]):.3f} |")
        print("\nsmooth height changes fitted to jigsaw's point statistics (linearised, jigsaw's parametrisation):")
        for line in fit_heights(lin, xyz):
            print("  " + line)
        print("\nthe package, a strip per image, 4 fixes each:")
        for s in (0.05, 1.0):
            print("  " + package_cross_check(root, lin, s))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
