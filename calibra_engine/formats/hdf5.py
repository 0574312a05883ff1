"""HDF5 adapter: robosuite (0.3, 1.x) and robomimic demonstration files as an EpisodeBatch.

Layouts (all under a top-level ``data`` group, one ``demo_N`` group per episode, sorted
numerically so ``demo_2`` < ``demo_10``; ``episode_index`` is ``N``):

- robosuite 1.x: ``demo_N/{states, actions}``; ``data.attrs["env_info"]`` is a JSON string
  with ``controller_configs``.
- robosuite 0.3: ``demo_N/{states, joint_velocities, gripper_actuations}``; the action is
  ``concat(joint_velocities, gripper_actuations)``.
- robomimic: ``demo_N/{actions, obs/<key>}``; ``data.attrs["env_args"]`` is a JSON string
  whose ``env_kwargs.control_freq`` is the control frequency. The state is the concatenation
  of the proprioceptive ``obs`` keys (``robotK_joint_pos``, ``robotK_eef_pos`` ...; arrays with
  more than two dimensions are images and are never read), else ``states``.
- Isaac Lab / Isaac Lab Mimic (``HDF5DatasetFileHandler``): the robomimic layout plus
  ``demo_N/{states/<asset>/..., initial_state/...}`` groups (recognised by ``initial_state``);
  the state is the concatenation of the proprioceptive ``obs`` keys ``joint_pos``,
  ``joint_vel``, ``eef_pos``, ``eef_quat``, ``gripper_pos`` present; ``obs/datagen_info``
  (4x4 poses, subtask signals) and camera arrays are not read. ``env_args`` holds only the
  env name, so the rate is the 20 Hz default with a warning.

Policies
--------
- Missing actions: a demo without an action dataset is skipped and named in
  ``batch.warnings`` when other demos of the file have actions (bad data is a finding). When no
  demo of a file has actions (a states-only recording) it is a ``SchemaError`` naming the
  explicit opt-in ``action_key="states"`` (``--action-key states``): physics states are not
  commands, so they are never substituted silently.
- Timestamps: HDF5 demos carry none. They are synthesized as ``step / fps_hz`` with
  ``fps_hz`` the declared control frequency (robomimic ``env_kwargs.control_freq``, robosuite
  ``env_info.control_freq`` or a ``control_freq`` attribute), else robosuite's default
  ``DEFAULT_CONTROL_FREQ_HZ`` = 20 Hz with a warning.
- Control mode: ``source.control`` is ``delta`` for OSC / IK / JOINT_POSITION controllers
  (robosuite's default ``control_delta``), ``velocity`` for JOINT_VELOCITY and the robosuite
  0.3 ``joint_velocities`` layout, None when undeclared or when files disagree.
- Gripper: for a single-arm robot the last action dimension is the gripper when the action
  has one more value than the arm controller takes (OSC_POSE: 6, OSC_POSITION: 3, joint
  controllers: the robot's joint count, e.g. Panda 7); robosuite 0.3 ``gripper_actuations``
  columns are the gripper. Gripper columns are named ``gripper`` and copied to
  ``extras["gripper"]``; other dimensions are ``action_0..``. With ``action_key`` no gripper is
  inferred.
- A directory is searched recursively for ``*.hdf5``/``*.h5``/``*.hdf`` files; their demos
  are appended in sorted relative-path order and ``episode_index`` is renumbered 0.. with a
  warning naming the files.
- States whose widths differ between demos (e.g. different tasks), or whose length differs
  from the demo's action length, are dropped (``state=None``) with a warning.
- Datasets are read only when numeric (dtype kinds b, i, u, f); object, string, vlen and
  compound datasets are rejected, so nothing is ever unpickled.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import DatasetSource, EpisodeBatch, offsets_from_lengths
from calibra_engine.errors import DatasetError, EpisodeError, SchemaError
from calibra_engine.formats.hdf5_env import FileInfo, file_info

__all__ = ["DEFAULT_CONTROL_FREQ_HZ", "HDF5_SUFFIXES", "is_hdf5", "load_hdf5"]

DEFAULT_CONTROL_FREQ_HZ = 20.0  # robosuite's default control_freq
HDF5_SUFFIXES = (".hdf5", ".h5", ".hdf")
_DEMO = re.compile(r"^demo_(\d+)$")
_PROPRIOCEPTION = re.compile(
    r"^robot\d+_(joint_pos|joint_vel|eef_pos|eef_quat|gripper_qpos|gripper_qvel)$"
    r"|^(joint_pos|joint_vel|eef_pos|eef_quat|gripper_pos)$"  # Isaac Lab (Mimic) obs names
)


@dataclass(frozen=True)
class _Demo:
    index: int
    action: NDArray[np.float64]
    state: NDArray[np.float64] | None
    n_gripper: int
    state_names: tuple[str, ...]


def is_hdf5(path: str | Path) -> bool:
    """True for an HDF5 file (by suffix or signature) or a directory holding ``*.hdf5`` files."""
    path = Path(path)
    if path.is_dir():
        return bool(_hdf5_files(path))
    return path.is_file() and (path.suffix.lower() in HDF5_SUFFIXES or h5py.is_hdf5(path))


def load_hdf5(
    path: str | Path,
    *,
    action_key: str | None = None,
    state_key: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> EpisodeBatch:
    """Load robosuite / robomimic demonstrations into an EpisodeBatch.

    Parameters
    ----------
    path : str or Path
        An HDF5 file, or a directory searched recursively for HDF5 files.
    action_key : str, optional
        Dataset(s) inside each demo used as the action, comma-separated to concatenate
        (``joint_velocities,gripper_actuations``); ``obs/`` may be left out. Default: the
        layout's action (see module docstring).
    state_key : str, optional
        Dataset(s) used as the state, same syntax (``states`` or ``robot0_eef_pos``).
    progress : callable(done, total), optional
        Called after each demo with the demos read so far and the total.

    Returns
    -------
    EpisodeBatch
        ``action`` (n_steps, n_action_dims) float32; ``timestamp_s`` synthesized from
        ``fps_hz`` (``timestamps_synthesized=True``).

    Raises
    ------
    DatasetError
        A file is not HDF5, or the directory holds no HDF5 file.
    SchemaError
        No ``data`` group or demos, a non-numeric dataset, action widths that differ, or no
        demo of a file with actions (unless ``action_key`` names the dataset to use).
    EpisodeError
        A demo has 0 steps.
    """
    root = Path(path)
    files = _hdf5_files(root) if root.is_dir() else [root]
    if not files:
        raise DatasetError(f"expected *.hdf5 files in directory {root}; found none", path=root)
    base = root if root.is_dir() else root.parent
    plans = [(file, file.relative_to(base).as_posix(), _demo_names(file, base)) for file in files]
    counter = _Progress(sum(len(demos) for _, _, demos in plans), progress)
    per_file = []
    for file, rel, demo_names in plans:
        try:
            info, demos = _read_file(file, rel, demo_names, action_key, state_key, counter)
        except OSError as err:  # a valid signature but unreadable content
            raise DatasetError(
                f"expected a readable HDF5 file; {rel} is truncated or corrupt ({err})", path=file
            ) from err
        demos, notes = _resolve_missing_actions(demos, rel)
        per_file.append((rel, info, demos, notes))
    return _assemble(per_file, root, renumber=len(files) > 1)


@dataclass
class _Progress:
    total: int
    callback: Callable[[int, int], None] | None
    done: int = 0

    def step(self) -> None:
        self.done += 1
        if self.callback is not None:
            self.callback(self.done, self.total)


def _read_file(
    file: Path,
    rel: str,
    demo_names: list[str],
    action_key: str | None,
    state_key: str | None,
    counter: _Progress,
) -> tuple[FileInfo, list[_Demo]]:
    with h5py.File(file, "r") as h5:
        info = file_info(h5["data"], demo_names)
        demos = []
        for name in demo_names:
            demos.append(_read_demo(h5["data"][name], name, rel, info, action_key, state_key))
            counter.step()
    return info, demos


def _hdf5_files(directory: Path) -> list[Path]:
    found = [p for p in directory.rglob("*") if p.suffix.lower() in HDF5_SUFFIXES and p.is_file()]
    return sorted(found, key=lambda p: p.relative_to(directory).as_posix())


def _demo_names(file: Path, base: Path) -> list[str]:
    rel = file.relative_to(base).as_posix()
    if not file.is_file():
        raise DatasetError(f"expected an HDF5 file at {rel}; found nothing", path=file)
    if not h5py.is_hdf5(file):
        raise DatasetError(
            f"expected an HDF5 file; {rel} is not HDF5 (no HDF5 signature)", path=file
        )
    try:
        h5 = h5py.File(file, "r")
    except OSError as err:
        raise DatasetError(
            f"expected a readable HDF5 file; {rel} is truncated or corrupt ({err})", path=file
        ) from err
    with h5:
        if not isinstance(h5.get("data"), h5py.Group):
            raise SchemaError(
                f"expected a top-level 'data' group in {rel}; found keys {sorted(h5.keys())}",
                path=file,
            )
        names = [k for k in h5["data"] if _DEMO.match(k) and isinstance(h5["data"][k], h5py.Group)]
        if not names:
            raise SchemaError(
                f"expected demo_N groups under 'data' in {rel}; found {sorted(h5['data'].keys())}",
                path=file,
            )
    return sorted(names, key=lambda k: int(_DEMO.match(k).group(1)))


def _read_keys(group: h5py.Group, keys: list[str], where: str) -> NDArray[np.float64]:
    """Numeric datasets ``keys`` (in the demo or its ``obs``) side by side, (n_steps, sum dims)."""
    columns = []
    for key in keys:
        node = group.get(key)
        if node is None and "obs" in group:
            node = group["obs"].get(key)
        if not isinstance(node, h5py.Dataset):
            found = sorted(group.keys()) + [f"obs/{k}" for k in group.get("obs", {})]
            raise SchemaError(f"expected dataset '{key}' in {where}; found {found}")
        if node.dtype.kind not in "biuf":
            raise SchemaError(
                f"expected a numeric dataset '{key}' in {where}; found dtype {node.dtype} "
                "(object, string and vlen data are never read)"
            )
        if node.ndim > 2:
            raise SchemaError(
                f"expected '{key}' in {where} of shape (n_steps, dim); found {node.shape} "
                "(image-like arrays are not read)"
            )
        width = int(np.prod(node.shape[1:]))  # 1 for a 1-D dataset
        columns.append(np.asarray(node[()], dtype=np.float64).reshape(node.shape[0], width))
    lengths = sorted({c.shape[0] for c in columns})
    if len(lengths) > 1:
        raise SchemaError(f"expected {keys} in {where} to have equal lengths; found {lengths}")
    return np.concatenate(columns, axis=1)


def _default_action_keys(group: h5py.Group) -> tuple[list[str] | None, int]:
    if "actions" in group:
        return ["actions"], 0
    if "joint_velocities" in group:
        gripper = group.get("gripper_actuations")
        if gripper is None:
            return ["joint_velocities"], 0
        return ["joint_velocities", "gripper_actuations"], int(np.prod(gripper.shape[1:]))
    return None, 0


def _default_state_keys(group: h5py.Group) -> list[str] | None:
    obs = group.get("obs")
    if isinstance(obs, h5py.Group):
        keys = [
            k
            for k in sorted(obs)
            if _PROPRIOCEPTION.match(k) and isinstance(obs[k], h5py.Dataset) and obs[k].ndim <= 2
        ]
        if keys:
            return keys
    # Isaac Lab keeps ``states`` as a group of per-asset datasets: not one state array
    return ["states"] if isinstance(group.get("states"), h5py.Dataset) else None


def _read_demo(
    group: h5py.Group,
    name: str,
    rel: str,
    info: FileInfo,
    action_key: str | None,
    state_key: str | None,
) -> _Demo:
    where = f"{rel} ({name})"
    if action_key is not None:
        action_keys, n_gripper = [k.strip() for k in action_key.split(",")], 0
    else:
        action_keys, n_gripper = _default_action_keys(group)
    state_keys = [k.strip() for k in state_key.split(",")] if state_key else None
    state_keys = state_keys or _default_state_keys(group)
    action = _read_keys(group, action_keys, where) if action_keys else np.empty((0, 0))
    state = _read_keys(group, state_keys, where) if state_keys else None
    if action_key is None and n_gripper == 0 and info.arm_dims is not None:
        n_gripper = 1 if action.shape[1] == info.arm_dims + 1 else 0
    index = int(_DEMO.match(name).group(1))
    if action_keys is None and state is None:
        raise SchemaError(
            f"expected 'actions', 'joint_velocities' or 'states' in {where}; "
            f"found {sorted(group.keys())}"
        )
    n_steps = action.shape[0] if action_keys else state.shape[0]
    if n_steps == 0:
        raise EpisodeError(f"expected at least one step in {where}; found 0", episode_index=index)
    return _Demo(index, action, state, n_gripper, _state_names(group, state_keys))


def _state_names(group: h5py.Group, state_keys: list[str] | None) -> tuple[str, ...]:
    if not state_keys or state_keys == ["states"]:
        return ()  # flattened simulator state: default names state_0..
    obs = group["obs"] if isinstance(group.get("obs"), h5py.Group) else group
    names = []
    for key in state_keys:
        dataset = obs[key] if key in obs else group[key]
        names += [f"{key}_{i}" for i in range(int(np.prod(dataset.shape[1:])))]
    return tuple(names)


def _resolve_missing_actions(demos: list[_Demo], rel: str) -> tuple[list[_Demo], list[str]]:
    missing = [d for d in demos if d.action.shape[1] == 0]
    if not missing:
        return demos, []
    if len(missing) < len(demos):
        names = ", ".join(f"demo_{d.index}" for d in missing)
        note = f"{rel}: skipped {len(missing)} demo(s) without actions (states only): {names}"
        return [d for d in demos if d.action.shape[1] > 0], [note]
    raise SchemaError(
        f"expected an action dataset ('actions', or 'joint_velocities' + 'gripper_actuations') "
        f"in the demos of {rel}; no demo has one (states only). To audit the simulator states "
        "as if they were actions, opt in with --action-key states (Python: action_key='states')"
    )


def _check_widths(per_file: list[tuple[str, FileInfo, list[_Demo], list[str]]]) -> None:
    first_rel, _, first_demos, _ = per_file[0]
    expected = first_demos[0].action.shape[1]
    for rel, _, demos, _ in per_file:
        for demo in demos:
            if demo.action.shape[1] != expected:
                raise SchemaError(
                    f"expected {expected} action values per step (as in {first_rel} "
                    f"demo_{first_demos[0].index}); found {demo.action.shape[1]} in {rel} "
                    f"(demo_{demo.index})"
                )


def _assemble(
    per_file: list[tuple[str, FileInfo, list[_Demo], list[str]]], root: Path, *, renumber: bool
) -> EpisodeBatch:
    _check_widths(per_file)
    demos = [d for _, _, file_demos, _ in per_file for d in file_demos]
    warnings = [note for *_, notes in per_file for note in notes]
    lengths = np.array([d.action.shape[0] for d in demos], dtype=np.int64)
    offsets = offsets_from_lengths(lengths)
    fps_per_file = [info.fps_hz or DEFAULT_CONTROL_FREQ_HZ for _, info, _, _ in per_file]
    undeclared = [rel for rel, info, _, _ in per_file if info.fps_hz is None]
    if undeclared:
        warnings.append(
            f"no control frequency declared in {', '.join(undeclared)}; timestamps "
            f"synthesized at robosuite's default {DEFAULT_CONTROL_FREQ_HZ:g} Hz"
        )
    if len(set(fps_per_file)) > 1:
        warnings.append(f"files declare different control frequencies {fps_per_file} Hz")
    step_fps_hz = np.repeat(
        np.repeat(fps_per_file, [len(d) for _, _, d, _ in per_file]).astype(np.float64), lengths
    )
    step = np.arange(offsets[-1], dtype=np.float64) - np.repeat(offsets[:-1], lengths)
    state, state_names = _assemble_state(demos, warnings)
    n_gripper = demos[0].n_gripper if all(d.n_gripper == demos[0].n_gripper for d in demos) else 0
    action = np.concatenate([d.action for d in demos])
    n_arm = action.shape[1] - n_gripper
    episode_index = np.array([d.index for d in demos], dtype=np.int64)
    if renumber:
        spans = ", ".join(f"{rel} ({len(d)} demos)" for rel, _, d, _ in per_file)
        warnings.append(f"episode_index renumbered 0..{len(demos) - 1} across files: {spans}")
        episode_index = np.arange(len(demos), dtype=np.int64)
    versions = sorted({info.version for _, info, _, _ in per_file})
    controls = {info.control for _, info, _, _ in per_file}
    control = controls.pop() if len(controls) == 1 else None  # files disagree: unknown
    return EpisodeBatch(
        action=action,
        state=state,
        timestamp_s=step / step_fps_hz,
        offsets=offsets,
        episode_index=episode_index,
        fps_hz=fps_per_file[0],
        timestamps_synthesized=True,
        action_names=_action_names(n_arm, n_gripper),
        state_names=state_names,
        extras={"gripper": action[:, n_arm:]} if n_gripper else {},
        source=DatasetSource("hdf5", str(root), "+".join(versions), control),
        warnings=tuple(warnings),
    )


def _action_names(n_arm: int, n_gripper: int) -> tuple[str, ...]:
    grippers = ["gripper"] if n_gripper == 1 else [f"gripper_{i}" for i in range(n_gripper)]
    return (*(f"action_{i}" for i in range(n_arm)), *grippers)


def _assemble_state(
    demos: list[_Demo], warnings: list[str]
) -> tuple[NDArray[np.float64] | None, tuple[str, ...]]:
    if any(d.state is None for d in demos):
        return None, ()
    widths = sorted({d.state.shape[1] for d in demos})
    if len(widths) > 1:
        warnings.append(f"state dropped: demos have different state widths {widths}")
        return None, ()
    mismatched = [d for d in demos if d.state.shape[0] != d.action.shape[0]]
    if mismatched:
        d = mismatched[0]
        warnings.append(
            f"state dropped: demo_{d.index} has {d.state.shape[0]} states for "
            f"{d.action.shape[0]} actions ({len(mismatched)} demo(s) differ)"
        )
        return None, ()
    return np.concatenate([d.state for d in demos]), demos[0].state_names
