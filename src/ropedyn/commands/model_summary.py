"""`ropedyn model-summary`: parameters of each part of a model and FLOPs of one prediction
(`ropedyn.models.summary`)."""

from __future__ import annotations

import argparse

from ropedyn.config import PRESET_NAMES
from ropedyn.models.registry import MODEL_NAMES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="default", choices=PRESET_NAMES, help="config preset")
    parser.add_argument("--model", default="lld", choices=MODEL_NAMES, help="model name")
    parser.add_argument("--latent-state", type=int, help="p (paper: 80)")
    parser.add_argument("--latent-action", type=int, help="q (paper: 80)")


def run(args: argparse.Namespace) -> int:
    from ropedyn.models.summary import summary_table

    overrides = {}
    if args.latent_state is not None:
        overrides["model_config.latent_state"] = args.latent_state
    if args.latent_action is not None:
        overrides["model_config.latent_action"] = args.latent_action
    print(summary_table(args.model, args.preset, overrides))
    return 0
