"""Where the four classifiers live, and how they are saved and loaded safely.

A model directory holds, per role (``ground``, ``colour_noise``, ``branches``, ``branch_context``):

- ``<role>.skops``: the fitted scikit-learn forest, written with :func:`skops.io.dump` (no pickle);
  loading accepts only the types in :data:`TRUSTED_TYPES` and refuses anything else;
- ``<role>.json``: ``version``, ``sha256`` of the ``.skops`` file, the feature names and feature
  version it was trained on, and the training metadata (seeds, tree counts, accuracy on held-out data).

The default directory is ``$TREESKEL_MODEL_DIR`` when set, else ``~/.local/share/treeskel/models``.
``treeskel train`` fills it; nothing is downloaded at run time.

Examples
--------
>>> import tempfile
>>> try:
...     load(tempfile.mkdtemp())
... except ModelError as err:
...     print(str(err).endswith("run `treeskel train`"))
True
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from treeskel.errors import ModelError
from treeskel.schema import ModelInfo

ROLES = ("ground", "colour_noise", "branches", "branch_context")

#: Types a model file may contain besides skops' built-in safe set (numpy arrays, sklearn estimators).
TRUSTED_TYPES = ["sklearn.tree._tree.Tree"]

#: Bumped when the on-disk layout or the meaning of a role changes.
FORMAT_VERSION = 1


def default_dir() -> Path:
    """``$TREESKEL_MODEL_DIR``, else ``~/.local/share/treeskel/models``."""
    env = os.environ.get("TREESKEL_MODEL_DIR")
    return Path(env).expanduser() if env else Path.home() / ".local" / "share" / "treeskel" / "models"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def content_digest(estimator: Any) -> str | None:
    """sha256 of a fitted forest's trees (structure, thresholds, leaf values) and classes.

    The ``.skops`` bytes differ between two dumps of the same forest (member names come from object
    ids), so reproducibility is checked on this digest instead. None for other estimators.
    """
    if not hasattr(estimator, "tree_") and not hasattr(estimator, "estimators_"):
        return None
    h = hashlib.sha256()
    h.update(np.asarray(estimator.classes_).tobytes())
    for tree in getattr(estimator, "estimators_", [estimator]):
        t = tree.tree_
        for arr in (t.children_left, t.children_right, t.feature, t.threshold, t.value):
            h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class StoredModel:
    """A loaded classifier with what is known about it."""

    estimator: Any
    info: ModelInfo
    feature_names: tuple[str, ...]
    metadata: dict

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.estimator.predict(X)


@dataclass(frozen=True)
class ModelSet:
    """The four classifiers of one run (``branch_context`` reads ``branches``' calls in their neighbourhood)."""

    ground: StoredModel
    colour_noise: StoredModel
    branches: StoredModel
    branch_context: StoredModel

    def infos(self) -> list[ModelInfo]:
        return [self.ground.info, self.colour_noise.info, self.branches.info, self.branch_context.info]


def save(estimator: Any, directory: Path | str, role: str, version: str, feature_names, metadata: dict) -> ModelInfo:
    """Write ``<role>.skops`` and ``<role>.json`` into ``directory``; returns the model's info."""
    if role not in ROLES:
        raise ModelError(f"unknown model role {role!r} (expected one of {', '.join(ROLES)})")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{role}.skops"
    import skops.io as sio

    tmp = path.with_suffix(".skops.tmp")
    sio.dump(estimator, tmp)
    os.replace(tmp, path)
    digest = _sha256(path)
    meta = {
        "name": role,
        "version": version,
        "sha256": digest,
        "format_version": FORMAT_VERSION,
        "content_sha256": content_digest(estimator),
        "feature_names": list(feature_names),
        **metadata,
    }
    (directory / f"{role}.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return ModelInfo(name=role, version=version, sha256=digest, source=str(directory))


def load_one(directory: Path | str, role: str, source: str | None = None) -> StoredModel:
    """Load and verify one model; :class:`ModelError` with a remedy on any problem."""
    directory = Path(directory)
    path, meta_path = directory / f"{role}.skops", directory / f"{role}.json"
    if not path.is_file() or not meta_path.is_file():
        raise ModelError(f"no trained models in {directory}: the {role} model is missing; run `treeskel train`")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as err:
        raise ModelError(f"{meta_path} is not readable model metadata ({err}); run `treeskel train`") from err
    if meta.get("format_version") != FORMAT_VERSION:
        raise ModelError(
            f"{path} has model format {meta.get('format_version')}, this treeskel needs {FORMAT_VERSION}; "
            "run `treeskel train` to rebuild the models"
        )
    import skops.io as sio

    digest = _sha256(path)
    if digest != meta.get("sha256"):
        raise ModelError(f"{path} does not match the sha256 in {meta_path.name}; run `treeskel train` to rebuild it")
    try:
        untrusted = sio.get_untrusted_types(file=path)
        unexpected = sorted(set(untrusted) - set(TRUSTED_TYPES))
        if unexpected:
            raise ModelError(f"{path} contains types that are not trusted: {', '.join(unexpected)}")
        estimator = sio.load(path, trusted=[t for t in untrusted if t in TRUSTED_TYPES])
    except ModelError:
        raise
    except Exception as err:  # skops raises many kinds of errors for damaged files
        raise ModelError(f"{path} could not be loaded ({type(err).__name__}: {err}); run `treeskel train`") from err
    info = ModelInfo(name=role, version=str(meta.get("version", "?")), sha256=digest, source=source or str(directory))
    return StoredModel(estimator, info, tuple(meta.get("feature_names", ())), meta)


def load(directory: Path | str, source: str | None = None) -> ModelSet:
    """Load the four models of a directory (each checked against its sha256 and trusted types).

    Raises
    ------
    ModelError
        When a model is missing, damaged, or of another format version.
    """
    return ModelSet(*(load_one(directory, role, source) for role in ROLES))


def load_default() -> ModelSet:
    """Load the models from :func:`default_dir` (their ``source`` reads ``default``)."""
    return load(default_dir(), source="default")


def exists(directory: Path | str | None = None) -> bool:
    """True when all four model files and their metadata are present in ``directory``."""
    directory = Path(directory) if directory is not None else default_dir()
    return all((directory / f"{r}.skops").is_file() and (directory / f"{r}.json").is_file() for r in ROLES)
