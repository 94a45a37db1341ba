"""The published numbers of Li et al. (L4DC 2020), as data, keyed by agent name.

Table 1 is from the paper's table; the difficulty-bin and replan-frequency success rates are read
off its figures (values as listed in docs/paper.md, whole percent).
"""

from __future__ import annotations

REACHABILITY = "WayPtNav-ReachabilityCost"
HEURISTICS = "WayPtNav-HeuristicsCost"
NO_DISTURBANCE = "WayPtNav-ReachabilityCost-NoDstb"
E2E_REACHABILITY = "E2E-ReachabilityCost"
E2E_HEURISTICS = "E2E-HeuristicsCost"
CALIBRATED = "WayPtNav-ReachabilityCost-Calibrated"  # beyond the paper: its future work

# reachnav's agent names -> the paper's
NAMES = {
    "wayptnav-reachability": REACHABILITY,
    "wayptnav-heuristic": HEURISTICS,
    "wayptnav-reachability-nodstb": NO_DISTURBANCE,
    "wayptnav-reachability-calibrated": CALIBRATED,
    "e2e-reachability": E2E_REACHABILITY,
    "e2e-heuristic": E2E_HEURISTICS,
}

# Table 1: 200 test tasks, replan at 4 Hz; (mean, std) over the tasks every method solved.
TABLE1 = {
    REACHABILITY: {
        "success_pct": 63.82,
        "time_s": (21.00, 8.00),
        "acceleration": (0.06, 0.01),
        "jerk": (0.94, 0.13),
    },
    HEURISTICS: {
        "success_pct": 52.26,
        "time_s": (18.82, 5.66),
        "acceleration": (0.07, 0.02),
        "jerk": (1.06, 0.15),
    },
    NO_DISTURBANCE: {
        "success_pct": 49.24,
        "time_s": (16.19, 4.8),
        "acceleration": (0.07, 0.01),
        "jerk": (0.98, 0.16),
    },
    E2E_REACHABILITY: {
        "success_pct": 8.04,
        "time_s": (19.55, 4.72),
        "acceleration": (0.07, 0.01),
        "jerk": (2.16, 0.30),
    },
    E2E_HEURISTICS: {
        "success_pct": 31.66,
        "time_s": (25.56, 9.85),
        "acceleration": (0.26, 0.06),
        "jerk": (9.06, 1.94),
    },
}

TABLE1_TASKS = 200
TABLE1_REPLAN_HZ = 4.0

# Success (%) by difficulty bin (expert's minimum obstacle distance), 500 tasks, WayPtNav.
DIFFICULTY_SUCCESS_PCT = {
    REACHABILITY: {"hard": 52.0, "medium": 70.0, "easy": 86.0},
    HEURISTICS: {"hard": 25.0, "medium": 65.0, "easy": 89.0},
}
DIFFICULTY_TASKS = {"hard": 242, "medium": 155, "easy": 102}

# Success (%) against replan frequency, 200 tasks, WayPtNav.
REPLAN_FREQUENCIES_HZ = (0.67, 1.0, 2.0, 4.0, 6.67)
REPLAN_SUCCESS_PCT = {
    REACHABILITY: (48.0, 53.0, 62.0, 64.0, 51.0),
    HEURISTICS: (45.0, 46.0, 51.0, 52.0, 47.0),
}
