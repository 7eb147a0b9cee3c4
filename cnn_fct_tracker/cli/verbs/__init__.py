# SPDX-License-Identifier: Apache-2.0
"""The verbs of ``cnn-fct``, one module each: ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``."""

from . import demo, evaluate, graph, models, mot2bag, overlay, params, synth, track, train_detector

#: Verb name -> its module, in ``--help`` order.
VERBS = {
    "synth": synth,
    "track": track,
    "eval": evaluate,
    "overlay": overlay,
    "mot2bag": mot2bag,
    "graph": graph,
    "train-detector": train_detector,
    "params": params,
    "models": models,
    "demo": demo,
}
