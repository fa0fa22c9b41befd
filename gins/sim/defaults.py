"""The simulator's built-in sensor set: the true constants of the bundled sample logs.

``calibration/sim-truth.toml`` holds these same values (a test keeps them equal);
``calibration/default-mems.toml`` is the documented default for a user's filter.
"""

from __future__ import annotations

import numpy as np

DEG = np.pi / 180

# A consumer MEMS IMU of the class the paper uses (ARW ~0.3 deg/sqrt(h), bias
# instability ~10 deg/h; VRW ~0.05 m/s/sqrt(h), ~50 ug), axes differing a little.
SIM_TRUTH: dict = {
    "meta": {
        "name": "sim-truth",
        "kind": "truth",
        "description": ("The constants the gins simulator used to make the bundled sample logs: "
                        "the truth to compare estimated profiles against. Not estimated from data."),
        "units": "SI (s, rad/s, m/s^2, T); *_deg in degrees",
    },
    "imu": {
        "mount": "flu",
        "gyro": {
            "T": [100.0, 150.0, 80.0],                       # s
            "K1": [7.0e-4, 8.0e-4, 9.0e-4],                  # rad/s*sqrt(s): sigma_GM = K1/sqrt(2T)
            "K2": [2.0e-7, 2.5e-7, 3.0e-7],                  # rad/s/sqrt(s)  (rate random walk)
            "K3": [8.7e-5, 9.5e-5, 1.1e-4],                  # rad/s/sqrt(Hz) (angle random walk)
            "bias_init": [2.0e-4, -1.5e-4, 3.0e-4],          # rad/s turn-on bias (the true value)
            "bias_init_std": [5.0e-4] * 3,                   # rad/s prior 1-sigma for a filter
            "lsb": 2.0**-14,                                 # rad/s quantization (a 16-bit, 125 deg/s part)
        },
        "accel": {
            "T": [200.0, 250.0, 300.0],
            "K1": [1.0e-2, 1.1e-2, 1.4e-2],                  # m/s^2*sqrt(s)
            "K2": [1.0e-5, 1.2e-5, 1.5e-5],                  # m/s^2/sqrt(s)
            "K3": [8.3e-4, 8.8e-4, 1.0e-3],                  # m/s^2/sqrt(Hz)
            "bias_init": [2.0e-3, -3.0e-3, 4.0e-3],          # m/s^2
            "bias_init_std": [5.0e-3] * 3,
            "lsb": 2.0**-11,                                 # m/s^2 (a 16-bit, 2 g part)
        },
    },
    "mag": {
        "mount": "flu",
        "hard_iron_T": [6.0e-6, -4.0e-6, 2.5e-6],
        # W: h = W (m - b); the simulator distorts with A = inv(W)
        "soft_iron": [[1.06, 0.03, -0.02], [0.03, 0.95, 0.015], [-0.02, 0.015, 1.02]],
        "noise_T": 5.0e-8,
        "lsb_T": 2.0**-30,
        "field_error_T": 0.0,     # T: the filter is given the exact calibration (no heading bias)
    },
    "aiding": {
        "speed_std": 0.01,        # m/s, white
        "depth_std": 0.02,        # m, white
        "direction_std_deg": 0.05,  # deg: the simulated vehicles move along their (turned) body x exactly
    },
}


DEFAULT_MEMS: dict = {
    "meta": {
        "name": "default-mems",
        "kind": "default",
        "description": ("Typical constants of a consumer MEMS IMU and a strapped-down magnetometer, "
                        "for a first run before a bench calibration. Replace with `gins calibrate`."),
        "units": "SI (s, rad/s, m/s^2, T); *_deg in degrees",
    },
    "imu": {
        "mount": "flu",
        "gyro": {"T": [100.0] * 3, "K1": [8.0e-4] * 3, "K2": [3.0e-7] * 3, "K3": [1.0e-4] * 3,
                 "bias_init_std": [5.0e-4] * 3},
        "accel": {"T": [250.0] * 3, "K1": [1.2e-2] * 3, "K2": [1.5e-5] * 3, "K3": [1.0e-3] * 3,
                  "bias_init_std": [5.0e-3] * 3},
    },
    "mag": {"mount": "flu", "hard_iron_T": [0.0, 0.0, 0.0],
            "soft_iron": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "noise_T": 1.0e-7},
    "aiding": {"speed_std": 0.02, "depth_std": 0.05},
}
