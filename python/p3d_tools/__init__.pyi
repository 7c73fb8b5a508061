# Type stubs of the native module, re-exported by p3d_tools/__init__.py.
from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, TypedDict, Union

from typing_extensions import Unpack

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
StrPath = Union[str, "PathLike[str]"]
Bands = Union[str, Sequence[float]]

DEFAULT_SEED: int

class EvalFlags(TypedDict, total=False):
    """The keyword flags of evaluate, Evaluator, evaluate_dirs and compare: the CLI's
    override flags (`--max-depth 80` is max_depth=80); None or absent: the preset's."""

    split: Optional[str]
    crop: Optional[str]
    min_depth: Optional[float]
    max_depth: Optional[float]
    gt_min: Optional[float]
    gt_max: Optional[float]
    scale: Optional[str]
    gt_scale: Optional[float]
    pred_scale: Optional[float]
    depth_bands: Optional[Bands]
    alignment_max_res: Optional[int]

class EvaluatorState(TypedDict):
    """Evaluator.state_dict(): its settings and its scores as compact bytes (every float as its bits)."""

    version: int
    dataset: str
    protocol: Optional[str]
    flags: Dict[str, Any]
    scores: bytes

class Report(Dict[str, Any]):
    """The `eval --json` document; a table in Jupyter, a DataFrame with to_pandas()/to_polars()."""

    def summary(self) -> List[Dict[str, Any]]: ...
    def _repr_html_(self) -> str: ...
    def to_pandas(self) -> Any: ...
    def to_polars(self) -> Any: ...

class Comparison(Dict[str, Any]):
    """The `compare --json` document; one row per metric in Jupyter and in to_pandas()/to_polars()."""

    def summary(self) -> List[Dict[str, Any]]: ...
    def _repr_html_(self) -> str: ...
    def to_pandas(self) -> Any: ...
    def to_polars(self) -> Any: ...

class PerImage(List[Dict[str, Any]]):
    """Per-image rows; a table in Jupyter, a DataFrame with to_pandas()/to_polars()."""

    def _repr_html_(self) -> str: ...
    def to_pandas(self) -> Any: ...
    def to_polars(self) -> Any: ...
__version__: str

def evaluate(
    gt: ArrayLike,
    pred: ArrayLike,
    dataset: str = "nyu",
    protocol: Optional[str] = None,
    **flags: Unpack[EvalFlags],
) -> Dict[str, Any]:
    """One image's nine metrics and valid_pixels under a preset (protocol="all": one dict per preset)."""
    ...

def evaluate_ibims(
    gt: StrPath,
    pred: StrPath,
    *,
    bootstrap: Optional[int] = None,
    ci: float = 95.0,
    seed: int = ...,
    pred_scale: Optional[float] = None,
) -> Dict[str, Any]:
    """The iBims-1 script v0.9's 14 figures of two folders: eval --dataset ibims --json's document."""
    ...

def evaluate_dirs(
    gt: Optional[StrPath] = None,
    pred: Optional[StrPath] = None,
    dataset: str = "nyu",
    protocol: Optional[str] = None,
    *,
    pairs: Optional[StrPath] = None,
    bootstrap: Optional[int] = None,
    ci: float = 95.0,
    seed: int = ...,
    **flags: Unpack[EvalFlags],
) -> Report:
    """Files scored as `p3d-tools eval --json` scores them (two directories, two files or pairs=LIST)."""
    ...

def compare(
    gt: Optional[StrPath] = None,
    pred_a: Optional[StrPath] = None,
    pred_b: Optional[StrPath] = None,
    dataset: str = "nyu",
    protocol: Optional[str] = None,
    *,
    names: Optional[Sequence[str]] = None,
    pairs: Optional[StrPath] = None,
    bootstrap: int = 1000,
    ci: float = 95.0,
    permutations: int = 10000,
    seed: int = ...,
    top: int = 10,
    **flags: Unpack[EvalFlags],
) -> Comparison:
    """Two prediction sets on the same ground truth: `p3d-tools compare --json`'s document."""
    ...

def compare_evaluators(
    a: "Evaluator",
    b: "Evaluator",
    names: Optional[Sequence[str]] = None,
    *,
    bootstrap: int = 1000,
    ci: float = 95.0,
    permutations: int = 10000,
    seed: int = ...,
    top: int = 10,
) -> Comparison:
    """compare()'s paired statistics over two Evaluators' scores, joined by id."""
    ...

class Evaluator:
    """Scores accumulated image by image or batch by batch; result() is the `eval --json` document."""

    def __init__(
        self,
        dataset: str = "nyu",
        protocol: Optional[str] = None,
        **flags: Unpack[EvalFlags],
    ) -> None: ...
    def add(self, gt: ArrayLike, pred: ArrayLike, id: Optional[str] = None) -> None:
        """Score one pair and keep it."""
        ...
    def add_batch(
        self,
        gts: Union[ArrayLike, Sequence[ArrayLike]],
        preds: Union[ArrayLike, Sequence[ArrayLike]],
        ids: Optional[Sequence[str]] = None,
    ) -> None:
        """Score a B x H x W batch in parallel with the GIL released; all or nothing."""
        ...
    def result(
        self, bootstrap: Optional[int] = None, ci: float = 95.0, seed: int = ...
    ) -> Report:
        """The `eval --json` document of the images added so far."""
        ...
    def per_image(self) -> PerImage:
        """One dict per image: id, [protocol,] the metrics and valid_pixels."""
        ...
    def __len__(self) -> int: ...
    def merge(self, other: "Evaluator") -> None:
        """Add another evaluator's images (same settings); an id in both counts once if its scores are the same bits."""
        ...
    def state_dict(self) -> EvaluatorState:
        """The evaluator as plain data (the scores as compact bytes) for transport; from_state() rebuilds it."""
        ...
    @classmethod
    def from_state(cls, state: EvaluatorState) -> "Evaluator":
        """The evaluator a state_dict() describes."""
        ...
    def __reduce__(self) -> Tuple[Any, Tuple[EvaluatorState]]: ...

def read_depth(path: StrPath, scale: Optional[float] = None) -> npt.NDArray[np.float32]:
    """A depth map in metres from .png (values / scale, default 1000), .npy, .exr or .pfm."""
    ...

def write_depth(path: StrPath, array: ArrayLike, scale: Optional[float] = None) -> None:
    """Write metres atomically; the extension picks the format (.png at scale, default 1000)."""
    ...

def read_rgb(path: StrPath) -> npt.NDArray[np.uint8]:
    """An RGB image (.png, .jpg) as H x W x 3 uint8."""
    ...

def fill_depth(
    rgb: ArrayLike,
    depth: ArrayLike,
    scale: Optional[float] = None,
    alpha: float = 1.0,
    paste_known: bool = False,
) -> npt.NDArray[np.float64]:
    """The NYU toolbox colorization fill of a raw depth map (metres), as `p3d-tools inpaint`."""
    ...

def crop(array: ArrayLike, name: str) -> Any:
    """The evaluation crop `name` (eigen-nyu, eigen-nyu-toolbox, garg, eigen-kitti, kb, none) as a view."""
    ...

class P3Depth:
    """The P3Depth network on the CPU, loaded as `p3d-tools infer --checkpoint` loads it."""

    def __init__(
        self,
        checkpoint: StrPath,
        threads: Optional[int] = None,
        *,
        dataset: Optional[str] = None,
        max_depth: Optional[float] = None,
        refinement_steps: int = 3,
    ) -> None: ...
    def predict(
        self, rgb: ArrayLike, dataset: Optional[str] = None
    ) -> Dict[str, Optional[npt.NDArray[np.float32]]]:
        """depth (framed as `infer --dataset`), depth_init, confidence, offsets, planes."""
        ...
    @property
    def max_depth(self) -> float: ...

def resize_depth(
    array: ArrayLike, width: int, height: int, scale: Optional[float] = None
) -> npt.NDArray[np.float32]:
    """Nearest-resize to width x height (holes stay holes), as `p3d-tools resize --to WxH`."""
    ...
