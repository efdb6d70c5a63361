"""The occlusion report (ifig_bench/experiment/occlusion.py) on real engine pictures."""

import numpy as np
import pytest

from backends.registry import available_backends, make_backend
from ifig_bench.cli import main
from ifig_bench.experiment.image_agreement import object_region
from ifig_bench.experiment.occlusion import PARK_SPOTS, measure_engine, measure_picture, parked_layout
from tasks import spec
from tasks.colours import colour_masks
from tasks.evaluation_set import evaluation_set
from tasks.layout import Layout

#: The arm parked South-East, clear of both pucks (tests/test_conformance.py's open layout).
OPEN = Layout.from_positions("multi", {"hand": [0.22, 0.42], "blue": [-0.12, 0.62], "green": [0.10, 0.68]})


def test_parked_layout_moves_only_the_hand_as_far_as_it_can():
    layout = evaluation_set("multi")[0].layout
    for name in ("blue", "green"):
        parked = parked_layout(layout, name)
        assert parked.position("blue").tolist() == layout.position("blue").tolist()
        assert parked.position("green").tolist() == layout.position("green").tolist()
        assert tuple(parked.position("hand")) in PARK_SPOTS
        gap = np.linalg.norm(parked.position("hand") - layout.position(name))
        for spot in PARK_SPOTS:  # no valid spot is farther from the object
            if np.linalg.norm(np.asarray(spot) - layout.position(name)) > gap + 1e-9:
                with pytest.raises(ValueError):
                    Layout.from_positions("multi", {**layout.to_dict(), "hand": list(spot)})


@pytest.fixture(scope="module")
def open_picture():
    backend = make_backend("mujoco", "multi", render=True)
    try:
        backend.set_layout(OPEN)
        return backend.render()
    finally:
        backend.close()


def test_visible_fraction_counts_the_footprint_the_arm_covers(open_picture):
    clear = {"blue": open_picture, "green": open_picture}
    assert measure_picture(open_picture, clear, OPEN).visible == {"blue": 1.0, "green": 1.0}
    covered = open_picture.copy()
    footprint = object_region(colour_masks(open_picture), "blue", OPEN)
    rows, cols = np.nonzero(footprint)
    half = rows < np.median(rows)  # the puck's top rows, painted arm red
    covered[rows[half], cols[half]] = (150, 10, 10)
    result = measure_picture(covered, clear, OPEN)
    assert result.visible["blue"] == pytest.approx(1 - half.sum() / footprint.sum())
    assert result.visible["green"] == 1.0
    assert result.arm_share == pytest.approx(measure_picture(open_picture, clear, OPEN).arm_share
                                             + half.sum() / footprint.size)
    covered[rows, cols] = (150, 10, 10)
    assert measure_picture(covered, clear, OPEN).visible["blue"] == 0.0


@pytest.mark.parametrize("backend_name", available_backends())
def test_every_engine_shows_an_open_layout_whole(backend_name):
    (result,) = measure_engine(backend_name, "multi", [OPEN])
    assert result.visible["blue"] > 0.9 and result.visible["green"] > 0.9
    assert 0.0 < result.arm_share < 0.5


def test_command_writes_one_row_per_object(tmp_path, capsys):
    out = tmp_path / "occlusion.csv"
    assert main(["occlusion", "--backend", "mujoco", "--task", "single", "--layouts", "3", "--output", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0].startswith("engine,task,layouts") and len(lines) == 1 + len(spec.get_task("single").objects)
    assert all(line.split(",")[2] == "3" for line in lines[1:])
    with pytest.raises(SystemExit):
        main(["occlusion", "--backend", "mujoco", "--layouts", "101"])
