"""The paper's own numbers (SAC '22, Tables 1 and 2, Section 4.1), to set beside the reproduction's."""

# Table 1: collision-rate gain over E2E, percentage points, per room, then the total average.
TABLE1 = {
    "tol": {"finalEnv": 7.6, "envTest1": 11.0, "envTest2": 8.0, "envTest3": 9.0, "envTest4": 14.0, "envTest5": 12.0,
            "average": 10.1},
    "ft": {"finalEnv": -2.0, "envTest1": -3.0, "envTest2": 1.0, "envTest3": -1.0, "envTest4": 3.0, "envTest5": -3.0,
           "average": -0.8},
}

# Table 2: violation rate (%), mean +- std over the 5 best models x 3 seeds.
TABLE2 = {
    "tol": {"Theta0": (5.7, 0.3), "Theta1": (6.3, 1.1), "Theta2": (5.2, 0.2), "Theta3": (9.6, 0.5),
            "Theta4": (7.5, 0.9), "mean": (6.86, None)},
    "e2e": {"Theta0": (12.5, 1.3), "Theta1": (8.8, 0.6), "Theta2": (11.4, 0.2), "Theta3": (9.2, 0.5),
            "Theta4": (10.3, 0.6), "mean": (10.44, None)},
    "ft": {"Theta0": (11.4, 0.4), "Theta1": (9.4, 0.5), "Theta2": (8.5, 0.1), "Theta3": (8.4, 0.8),
           "Theta4": (9.4, 1.3), "mean": (9.42, None)},
}

# Training (Fig. 4a): E2E needs about 6M steps to a constant high success rate, above 80 %.
E2E_TRAINING_SUCCESS = 0.80

# Section 4.1: "the steps required to reach the constant high success rate by the E2E methodology ... are 6M".
E2E_STEPS_TO_HIGH_SUCCESS = 6_000_000

# Table 2's spread is over "the 5 best models x 3 seeds" of each method.
TABLE2_NETWORKS = 15


class _Names(dict):
    """A method the paper does not name is shown by its own name."""

    def __missing__(self, key: str) -> str:
        return key


METHOD_NAMES = _Names({"e2e": "E2E", "tol": "ToL", "ft": "FT", "tol-authors": "ToL (authors' code)",
                       "tol-paper": "ToL (paper's text)", "tol-layer0": "ToL (layer 0 only)"})


def method_name(method: str) -> str:
    """How a method is shown: the paper's name for its three, the method's own name otherwise."""
    return METHOD_NAMES[method]


def paper_table1(method: str, room: str) -> float | None:
    """The paper's Table 1 gain of `method` in `room` ("average": its total average); None where it has none."""
    return TABLE1.get(method, {}).get(room)


def paper_table2(method: str, prop: str) -> tuple[float, float | None] | None:
    """The paper's Table 2 (mean, std) of `method` and property `prop` ("mean": over its five); None: none."""
    return TABLE2.get(method, {}).get(prop)
