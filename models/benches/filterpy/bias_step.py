"""The bias filter's step of benches/ekf.rs (predict + one range-bearing update, from the same
state every time) with FilterPy's ExtendedKalmanFilter, written as FilterPy's documentation
writes an EKF: numpy Jacobians by hand, predict_x overridden for the nonlinear f, an angle
residual. Prints the median time per step [ns]; with --check VALUES (the Rust filter's mean and
P after the step, column-major), first checks that the step is the same to 1e-12."""

import argparse
import math
import timeit

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

DT, V, OMEGA, D = 0.005, 1.0, 0.1, 0.4
QU = np.diag([0.05**2, 0.02**2])  # input noise density [(m/s)^2 s, (rad/s)^2 s]
DRIFT = 1e-4  # bias random-walk density [rad/s/sqrt(s)]
R = np.diag([0.1**2, 0.01**2])
Z, LANDMARK = np.array([11.0, 0.35]), (10.0, 5.0)
X0 = np.array([0.0, 0.0, 0.1, 0.0])
P0 = np.diag([0.1**2, 0.1**2, 0.05**2, 0.02**2])


def wrap(a):
    return math.remainder(a, 2.0 * math.pi)


class BiasEkf(ExtendedKalmanFilter):
    def predict_x(self, u=0):
        x, y, phi, b = self.x
        self.x = np.array([x + DT * V * math.cos(phi), y + DT * V * math.sin(phi), wrap(phi + DT * (OMEGA - b)), b])


def step(f):
    # J, and Q from the input noise and the bias walk (integrated over the step), at the prior.
    phi = f.x[2]
    s, c = math.sin(phi), math.cos(phi)
    f.F = np.array([[1, 0, -DT * V * s, 0], [0, 1, DT * V * c, 0], [0, 0, 1, -DT], [0, 0, 0, 1.0]])
    ju = np.array([[DT * c, 0], [DT * s, 0], [0, DT], [0, 0.0]])
    q = ju @ QU @ ju.T / DT
    w = DRIFT**2
    q[2, 2] += w * DT**3 / 3
    q[2, 3] -= w * DT**2 / 2
    q[3, 2] -= w * DT**2 / 2
    q[3, 3] += w * DT
    f.Q = q
    f.predict()
    f.update(Z, h_jacobian, h, R=R, residual=residual)
    f.P = (f.P + f.P.T) / 2


def sensor(x):
    return x[0] + D * math.cos(x[2]), x[1] + D * math.sin(x[2])


def h(x):
    xs, ys = sensor(x)
    dx, dy = LANDMARK[0] - xs, LANDMARK[1] - ys
    return np.array([math.hypot(dx, dy), wrap(math.atan2(dy, dx) - x[2])])


def h_jacobian(x):
    xs, ys = sensor(x)
    dx, dy = LANDMARK[0] - xs, LANDMARK[1] - ys
    r2 = dx * dx + dy * dy
    r = math.sqrt(r2)
    s, c = math.sin(x[2]), math.cos(x[2])
    dxs, dys = -D * s, D * c
    return np.array([
        [-dx / r, -dy / r, -(dx * dxs + dy * dys) / r, 0.0],
        [dy / r2, -dx / r2, (dy * dxs - dx * dys) / r2 - 1.0, 0.0],
    ])


def residual(a, b):
    d = a - b
    d[1] = wrap(d[1])
    return d


def fresh():
    f = BiasEkf(dim_x=4, dim_z=2)
    f.x, f.P = X0.copy(), P0.copy()
    return f


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--check", help="the Rust filter's mean and P after the step")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    if args.check:
        expected = np.array([float(v) for v in args.check.split()])
        f = fresh()
        step(f)
        got = np.concatenate([f.x, f.P.flatten(order="F")])
        worst = np.max(np.abs(got - expected) / (1.0 + np.abs(expected)))
        assert worst < 1e-12, f"FilterPy's step differs from the Rust filter's by {worst:e}"
        print(f"same step as the Rust filter: largest difference {worst:.1e}")
    f = fresh()
    n = 20000

    def one():
        f.x, f.P = X0.copy(), P0.copy()
        step(f)

    times = timeit.repeat(one, number=n, repeat=args.repeats)
    print(f"{sorted(times)[len(times) // 2] / n * 1e9:.0f}")


if __name__ == "__main__":
    main()
