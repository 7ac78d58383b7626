"""One exception root for everything treeskel raises on purpose.

Catch :class:`TreeskelError` to handle any expected failure (bad file, bad parameter, a cloud the
pipeline cannot use); anything else escaping the library is a bug.
"""


class TreeskelError(Exception):
    """Root of every error treeskel raises on purpose. ``str(err)`` is one readable line."""


class CloudReadError(TreeskelError):
    """A file could not be read as a point cloud: unknown format, truncated, corrupt or hostile."""


class CloudWriteError(TreeskelError):
    """A cloud could not be written (unsupported field type, unwritable path)."""


class ParameterError(TreeskelError, ValueError):
    """A parameter value is out of range or inconsistent with the others."""


class PipelineError(TreeskelError):
    """The pipeline cannot produce a result from this cloud (e.g. no tree found at all)."""


class ModelError(TreeskelError):
    """A classifier model is missing, has the wrong version or cannot be loaded safely."""


class ReferenceFormatError(TreeskelError):
    """A reference graph or label file for evaluation does not follow the documented format."""
