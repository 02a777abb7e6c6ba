"""Published numbers of the thesis (gain tables 3.1-3.4, results tables 3.5-3.6, 4.1-4.2).

Kept only for comparison in reports; the simulator never reads them.
ITAE in rad*s (m*s for base_linear); settling times in s, None = "N.E.".
"""

from __future__ import annotations

GAINS = {
    "pd": {"waist": (6630.0, 5740.0), "shoulder": (18000.0, 800.0), "elbow": (51400.0, 1040.0),
           "base_angular": (880.0, 72.0), "base_linear": (40.0, 68.0)},
    "ctp": {"waist": (331500.0, 28700.0), "shoulder": (90000.0, 514000.0), "elbow": (8000.0, 5200.0),
            "base_angular": (44000.0, 3600.0), "base_linear": (11110.0, 150.0)},
    "pd_noise": {"waist": (1009.0, 88.0), "shoulder": (3490.0, 113.0), "elbow": (2000.0, 40.0),
                 "base_angular": (17920.0, 100.0), "base_linear": (557.0, 89.0)},
}
"""(Kp, Kd) per axis: PD tuned in simulation (3.2.1, 3.3.1), CTP used on hardware (tables 3.1, 3.2),
PD tuned with sensor noise (tables 3.3, 3.4)."""

# table 3.5 (arm) and 3.6 (base): per axis
# (itae_pd, itae_ctp, t_pd, t_ctp, noisy_itae_pd, noisy_itae_ctp, noisy_t_pd, noisy_t_ctp)
RESULTS = {
    "waist": (1.400e-4, 5.194e-7, 14.97, 1.352, 0.200, 3.090e-6, 1.392, 1.417),
    "shoulder": (7.914e-3, 1.336e-5, None, None, 0.914, 31.80e-3, None, None),
    "elbow": (7.910e-3, 8.627e-7, 14.65, 7.161, 0.170, 1.183e-3, None, None),
    "base_angular": (1.636e-3, 1.363e-3, 1.78, 1.58, 0.626, 0.325, 2.985, 1.62),
    "base_linear": (0.658, 0.1469, None, 5.413, 1.405, 0.598, 6.6, 2.83),
}
