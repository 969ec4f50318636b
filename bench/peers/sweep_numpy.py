"""The peer of `supervisor bench-sim`: the paper's gain search as a control engineer would
write it in numpy, vectorised over the gain combinations.

Preset set1 with the ring topology and a perfect camera: 4 differential-drive robots
(R = 0.05 m, L = 0.20 m, wheels limited to 6.9 rad/s) on a formation of radius 0.2 m turning
at 0.1 rad/s around a centre that circles the origin (radius 0.7 m, 0.1 rad/s), sampled at
30 Hz for one revolution (62.83 s). Per sample: the errors (eq. 5, 6), the control law
(eq. 3, 4), the dynamic extension (eq. 34: acceleration along the heading is integrated into
the speed command, turn rate from the lateral part divided by that speed), wheel speeds
(eq. 35) clamped, and the exact unicycle over the period. Objective: the sum over samples of
the robots' mean position error norm; a combination is kept if some wheel is at its limit
for less than 0.5 s.

    apt-get install python3-numpy            # or: pip install numpy
    python3 bench/peers/sweep_numpy.py 8     # 8 values per gain: 8^4 = 4,096 simulations

It prints "... in X s = Y simulations/s ..." (what bench-sim reads) and the best gains.
"""
import sys
import time

import numpy as np

ROBOTS = 4
WHEEL_R, AXLE, WHEEL_MAX, V_MIN = 0.05, 0.20, 6.9, 1e-3
RATE = 30.0
DURATION = 2 * np.pi / 0.1
SATURATION_LIMIT_S = 0.5
# where set1's robots start, relative to their slots (m)
START_OFFSETS = np.array([[0.06, -0.02], [0.01, 0.04], [-0.03, -0.05], [0.02, 0.03]])


def reference(t):
    """Slot position, velocity and acceleration of every robot at time t, shape (ROBOTS, 2)."""
    rate_c, radius_c = 0.1, 0.7
    centre = radius_c * np.array([np.cos(rate_c * t), np.sin(rate_c * t)])
    centre_v = radius_c * rate_c * np.array([-np.sin(rate_c * t), np.cos(rate_c * t)])
    centre_a = -rate_c * rate_c * centre
    turn, radius = 0.1, 0.2
    angle = turn * t + 2 * np.pi * np.arange(ROBOTS) / ROBOTS
    out = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    along = np.stack([-np.sin(angle), np.cos(angle)], axis=1)
    return (
        centre + radius * out,
        centre_v + radius * turn * along,
        centre_a - radius * turn * turn * out,
    )


def ring():
    adjacency = np.zeros((ROBOTS, ROBOTS))
    for i in range(ROBOTS):
        adjacency[i, (i + 1) % ROBOTS] = adjacency[(i + 1) % ROBOTS, i] = 1.0
    return adjacency


def search(gains):
    """Simulates every row (alpha, beta, gamma, delta) of `gains` at once; returns the summed
    error norm and the saturated time of each."""
    count = len(gains)
    alpha, beta, gamma, delta = (gains[:, k, None, None] for k in range(4))
    laplacian = np.diag(ring().sum(axis=1)) - ring()
    dt = 1.0 / RATE
    pos0, vel0, _ = reference(0.0)
    pos = np.repeat((pos0 + START_OFFSETS)[None], count, axis=0)
    heading = np.repeat(np.arctan2(vel0[:, 1], vel0[:, 0])[None], count, axis=0)
    speed = np.repeat(np.hypot(vel0[:, 0], vel0[:, 1])[None], count, axis=0)
    speed_cmd = speed.copy()
    summed = np.zeros(count)
    saturated = np.zeros(count)
    for k in range(int(round(DURATION * RATE))):
        want_p, want_v, want_a = reference(k * dt)
        cos, sin = np.cos(heading), np.sin(heading)
        e = pos - want_p
        de = np.stack([speed * cos, speed * sin], axis=-1) - want_v
        summed += np.sqrt((e * e).sum(axis=-1)).mean(axis=-1)
        consensus = gamma * (laplacian @ e) + delta * (laplacian @ de)
        u = want_a - beta * de - alpha * e - consensus
        forward = u[..., 0] * cos + u[..., 1] * sin
        lateral = -u[..., 0] * sin + u[..., 1] * cos
        v_div = np.where(np.abs(speed_cmd) < V_MIN, np.where(speed_cmd < 0, -V_MIN, V_MIN), speed_cmd)
        turn = lateral / v_div
        speed_cmd = speed_cmd + forward * dt
        right = (speed_cmd + turn * AXLE / 2) / WHEEL_R
        left = (speed_cmd - turn * AXLE / 2) / WHEEL_R
        at_limit = (np.abs(right) >= WHEEL_MAX) | (np.abs(left) >= WHEEL_MAX)
        saturated += at_limit.any(axis=-1) * dt
        right, left = np.clip(right, -WHEEL_MAX, WHEEL_MAX), np.clip(left, -WHEEL_MAX, WHEEL_MAX)
        speed = WHEEL_R * (right + left) / 2
        omega = WHEEL_R * (right - left) / AXLE
        # the exact unicycle over one period at constant speed and turn rate
        half = omega * dt / 2
        chord = np.where(np.abs(half) > 1e-12, np.sin(half) / np.where(half == 0, 1, half), 1.0)
        mid = heading + half
        step = speed * dt * chord
        pos = pos + np.stack([step * np.cos(mid), step * np.sin(mid)], axis=-1)
        heading = heading + omega * dt
    return summed, saturated


def main():
    per_gain = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    grid = np.linspace(0.0, 1.0, 32)[1:-1]  # the paper's 30 values in (0, 1)
    values = grid[:: max(1, 30 // per_gain)][:per_gain]
    mesh = np.array(np.meshgrid(values, values, values, values, indexing="ij"))
    gains = mesh.reshape(4, -1).T
    started = time.perf_counter()
    summed = np.empty(len(gains))
    saturated = np.empty(len(gains))
    for lo in range(0, len(gains), 1024):
        summed[lo:lo + 1024], saturated[lo:lo + 1024] = search(gains[lo:lo + 1024])
    took = time.perf_counter() - started
    kept = np.where(saturated < SATURATION_LIMIT_S, summed, np.inf)
    best = int(np.argmin(kept))
    print(
        f"numpy peer: {len(gains)} simulations in {took:.2f} s = {len(gains) / took:.1f} "
        f"simulations/s; best alpha, beta, gamma, delta = {np.round(gains[best], 4).tolist()}, "
        f"summed error norm {summed[best]:.6f} m"
    )


if __name__ == "__main__":
    main()
