import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "configs"


@pytest.fixture(scope="session")
def anam():
    from plant.vehicle import load_vehicle
    return load_vehicle(CONFIGS / "vehicles" / "anam2015.yaml")


@pytest.fixture(scope="session")
def anam_bottom_heavy():
    from plant.vehicle import load_vehicle
    return load_vehicle(CONFIGS / "vehicles" / "anam2015_bottom_heavy.yaml")


@pytest.fixture(scope="session")
def bluerov():
    from plant.vehicle import load_vehicle
    return load_vehicle(CONFIGS / "vehicles" / "bluerov2_heavy.yaml")


def run_hil(*args, timeout=300):
    """Run the installed `hil` command as a user would, in a real process."""
    import subprocess
    return subprocess.run([sys.executable, "-m", "hil.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)
