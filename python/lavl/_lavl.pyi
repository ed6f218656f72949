"""Type stubs of the extension module (python/src/lib.rs)."""

import os
from typing import Literal, Optional, TypedDict, Union, final, type_check_only

import numpy as np
import numpy.typing as npt

__all__ = ["FORMAT_VERSION", "LoadError", "Policy", "StepError"]

FORMAT_VERSION: int

_F32 = npt.NDArray[np.float32]
_ArrayLike = npt.ArrayLike
_Kernels = Literal["best", "generic", "avx512", "avxvnni", "avx2", "neon"]

class LoadError(ValueError):
    """A blob the runtime's loader refused: the message is the runtime's."""

    kind: str
    """The runtime's ``LoadError`` variant, e.g. ``"CrcMismatch"``."""

class StepError(ValueError):
    """A call the runtime refused: the message is the runtime's."""

    kind: str
    """The runtime's ``StepError`` variant, e.g. ``"NonFinite"``."""
    row: Optional[int]
    """The failing row of a ``*_batch`` call; None for a single call."""

@type_check_only
class Dims(TypedDict):
    obs_dim: int
    goal_dim: int
    action_dim: int
    subgoal_dim: int
    latent_dim: int

@type_check_only
class Network(TypedDict):
    input_dim: int
    widths: list[int]
    dtypes: list[str]
    layer_norm: bool

@type_check_only
class Metadata(TypedDict):
    env_id: str
    kind: Literal["hierarchical", "flat"]
    has_value: bool
    dtype: str
    agent: str
    dataset: str
    train_steps: int
    trainer_revision: str
    subgoal_steps: int
    discount: float
    action_low: list[float]
    action_high: list[float]
    crc: int
    blob_bytes: int
    kernels: str
    networks: dict[str, Network]

@final
class Policy:
    """A validated model blob and the scratch memory to step it."""

    @staticmethod
    def load(
        path: Union[str, "os.PathLike[str]"],
        *,
        kernels: _Kernels = "best",
        replan_every: int = 1,
    ) -> Policy: ...
    @staticmethod
    def from_bytes(
        data: Union[bytes, bytearray, memoryview],
        *,
        kernels: _Kernels = "best",
        replan_every: int = 1,
    ) -> Policy: ...
    @property
    def dims(self) -> Dims: ...
    @property
    def metadata(self) -> Metadata: ...
    @property
    def kernels(self) -> str: ...
    @property
    def current_subgoal(self) -> _F32: ...
    def reset(self) -> None: ...
    def step(self, obs: _ArrayLike, goal: _ArrayLike, out: Optional[_F32] = None) -> _F32: ...
    def subgoal(self, obs: _ArrayLike, goal: _ArrayLike, out: Optional[_F32] = None) -> _F32: ...
    def action(self, obs: _ArrayLike, subgoal: _ArrayLike, out: Optional[_F32] = None) -> _F32: ...
    def value(self, obs: _ArrayLike, goal: _ArrayLike) -> float: ...
    def encode_goal(self, goal: _ArrayLike, out: Optional[_F32] = None) -> _F32: ...
    def step_batch(self, obs: _ArrayLike, goals: _ArrayLike, out: Optional[_F32] = None) -> _F32: ...
    def subgoal_batch(
        self, obs: _ArrayLike, goals: _ArrayLike, out: Optional[_F32] = None
    ) -> _F32: ...
    def action_batch(
        self, obs: _ArrayLike, subgoals: _ArrayLike, out: Optional[_F32] = None
    ) -> _F32: ...
    def value_batch(self, obs: _ArrayLike, goals: _ArrayLike, out: Optional[_F32] = None) -> _F32: ...
    def encode_goal_batch(self, goals: _ArrayLike, out: Optional[_F32] = None) -> _F32: ...
