"""Small settings shared by the examples: where they write, and the small Bed_R dataset and models."""

import argparse
from pathlib import Path

from fallplan import room_path
from fallplan.patient.dataset import load_dataset
from fallplan.patient.generate import generate_dataset
from fallplan.prediction.training import train_models
from fallplan.room import load_room

ROOM = room_path("room2")
PAIRS = "Bed_R:Toilet,Bed_R:Main Door"


def output_folder(description: str) -> Path:
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", default="example-out", help="output folder (default example-out)")
    out = Path(parser.parse_args().out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def small_dataset(out: Path):
    """Five walks per pair and mode from Bed_R (made once, then reused)."""
    folder = out / "dataset"
    if not (folder / "manifest.yaml").is_file():
        generate_dataset(ROOM, folder, pairs=PAIRS, per_pair=5, mode="both", seed=0, workers=1, progress=False)
    return load_dataset(folder)


def small_models(out: Path) -> Path:
    """Motion models of the small dataset (trained once, then reused)."""
    folder = out / "models"
    if not (folder / "models.yaml").is_file():
        room = load_room(ROOM)
        goal_xy = {p.name: p.goal.pose.xy for p in room.places if p.goal is not None}
        train_models(small_dataset(out), goal_xy, folder, max_points=300)
    return folder
