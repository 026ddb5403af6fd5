"""Controllers shipped with oscar_kit (``oscar_kit/data/controllers/``).

Each file is a :class:`~oscar_kit.network.ControllerNetwork` whose metadata records how it was
made (command, seed, version, git revision) and what it measured; ``load_pretrained("primary",
mode="hand")`` returns one. A secondary network is meant to run after the primary of the same
mode (:class:`~oscar_kit.controller.TwoStageController`, :func:`pretrained_two_stage`).

They come from the reproduction of the ``default`` recipe (``oscar-kit reproduce``: 10 runs in
hand mode, 3 in full-arm mode; ``docs/reproduction/``): per mode, the run whose primary did best
on the validation protocol over training targets (:func:`oscar_kit.reproduce.select_run`; the
test set plays no part), its primary and the secondary evolved on it: seed 3 in hand mode,
seed 0 in full-arm mode. The hand primary decodes its magnitude units with the full step at
0.8 (``full_step_at``, as it records); its run was made by the sweep that measured that knob,
with the recipe's settings otherwise, and read back by ``reproduce``. Each primary is SANE's
network, then the recipe's CMA-ES polish (``metadata["polish"]``) and its reflex, which reads
the sensors in the hand's frame (``paper_camera``; its secondary reads them there too). They
were evolved, and are replayed, under saturating joint limits and the sensor layout they
record.
"""

from __future__ import annotations

from importlib import resources

from oscar_kit.collision import MODES, Mode, check_mode
from oscar_kit.controller import TwoStageController
from oscar_kit.errors import FileFormatError, check_choice
from oscar_kit.network import STAGES, ControllerNetwork

CONTROLLERS_DIR = ("data", "controllers")


def pretrained_names() -> tuple[str, ...]:
    """The shipped controllers, as ``"<stage>_<mode>"``."""
    folder = resources.files("oscar_kit").joinpath(*CONTROLLERS_DIR)
    if not folder.is_dir():
        return ()
    return tuple(
        sorted(p.name[: -len(".npz")] for p in folder.iterdir() if p.name.endswith(".npz"))
    )


def load_pretrained(stage: str = "primary", mode: Mode = "hand") -> ControllerNetwork:
    """The shipped network of ``stage`` (``"primary"``/``"secondary"``) evolved in ``mode``.

    Raises:
        UnknownName: An unknown stage or mode.
        FileFormatError: No such controller is shipped (the message lists those that are).
    """
    check_choice("stage", stage, tuple(STAGES))
    check_mode(mode)
    name = f"{stage}_{mode}"
    if name not in pretrained_names():
        raise FileFormatError(
            f"no shipped {stage} controller for {mode!r} mode; shipped: "
            f"{', '.join(pretrained_names()) or 'none'} (modes: {', '.join(MODES)})"
        )
    path = resources.files("oscar_kit").joinpath(*CONTROLLERS_DIR, f"{name}.npz")
    with resources.as_file(path) as file:
        return ControllerNetwork.load(file)


def pretrained_two_stage(
    mode: Mode = "hand", *, handover_within_cm: float | None = None
) -> TwoStageController:
    """The shipped primary followed by the shipped secondary of ``mode`` (the secondary taking
    over only where the primary ended less than ``handover_within_cm`` from the target, if
    given: :class:`~oscar_kit.controller.TwoStageController`)."""
    return TwoStageController(
        load_pretrained("primary", mode),
        load_pretrained("secondary", mode),
        handover_within_cm=handover_within_cm,
    )


__all__ = ["load_pretrained", "pretrained_names", "pretrained_two_stage"]
