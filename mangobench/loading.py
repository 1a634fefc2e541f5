"""Any task's dataset by name or path, as the ``MultiAgentDataset`` the algorithms train on.

The one place that asks each simulator family for its files: the algorithms (``baselines``) call this and see
only ``mango_core.multiagent_dataset``, never ogbench or robosuite.
"""

from __future__ import annotations

from pathlib import Path

import mango_manip
from mango_core.hdf5 import read_h5
from mango_manip import dataset_files as manip_files


def load_dataset(name_or_path, agent_conf: str | None = None, obs: str | None = None):
    """The dataset ``--dataset`` names (a task, or an ``.hdf5``/``.npz`` path) under ``agent_conf``
    (``None``: the only factorization of a manipulation task, a pointmaze task or a `mango devdata` file), its
    agents observing ``obs``: ``pixels`` or ``state`` for manipulation (``None``: pixels), ``state`` (or
    ``None``) for locomotion, whose datasets are state vectors."""
    if _is_manip(name_or_path, agent_conf):
        return manip_files.load_multiagent(name_or_path, obs=obs or "pixels")
    if obs not in (None, "state"):
        raise ValueError(f"--obs {obs}: locomotion datasets are state vectors; leave --obs out for {name_or_path}")
    from mango_loco import load_dataset as load_loco

    return load_loco(name_or_path, agent_conf)


def describe_dataset(name_or_path, agent_conf: str | None = None) -> tuple[str, str]:
    """(task, agent_conf) of the dataset ``load_dataset`` would give (``task_of`` it), from its name or its
    file's attributes without loading any data: what the settings' checks need before the data loads."""
    if _is_manip(name_or_path, agent_conf):
        if str(name_or_path) in mango_manip.TASKS:
            return str(name_or_path), manip_files.AGENT_CONF
        return str(read_h5(Path(name_or_path).expanduser(), attrs_only=True)[1].get("name")), manip_files.AGENT_CONF
    from mango_loco.dataset_files import describe

    return describe(name_or_path, agent_conf)


def _is_manip(name_or_path, agent_conf) -> bool:
    """Whether a dataset is a manipulation one (refusing a factorization it lacks); a checkpoint, or a name that is
    neither a file nor a task, is refused here."""
    path = Path(name_or_path)
    if path.suffix in (".pt", ".pth") and path.is_file():  # a run's checkpoint, given where its data goes
        raise ValueError(f"--dataset {path} is a checkpoint, not a dataset; --dataset wants a task name or a dataset "
                         "file (.hdf5 or .npz, from `mango datagen` or `mango devdata`)")
    if str(name_or_path) in mango_manip.TASKS or manip_files.is_manip_file(path):
        if agent_conf not in (None, manip_files.AGENT_CONF):
            raise ValueError(f"manipulation datasets have one factorization, {manip_files.AGENT_CONF} (one arm per "
                             f"agent), not {agent_conf!r}; leave --agent-conf out")
        return True
    # mango_loco imports gymnasium and ogbench's task list: not here, where a manipulation dataset loads without
    # them (the GPU check's machine has no simulators; benchmarks/gpu_check.sh)
    from mango_loco.tasks import LOCO_TASKS

    if not path.exists() and str(name_or_path) not in LOCO_TASKS and not path.suffix:
        raise ValueError(f"unknown dataset {name_or_path!r}: not a file, nor a task "
                         f"({', '.join(mango_manip.TASKS)}, or a locomotion task from `mango envs`)")
    return False


def task_of(ds) -> str:
    """The task a dataset was made for (a file's ``task`` attribute, else its name)."""
    return str(ds.meta.get("task", ds.name))



def dataset_of_config(config: dict):
    """The dataset a resolved run config (``config.json``, a checkpoint's ``config``) names: what
    ``baselines.train.train(..., resume=True)`` continues on."""
    return load_dataset(config["dataset"], config.get("agent_conf"), config.get("obs"))
