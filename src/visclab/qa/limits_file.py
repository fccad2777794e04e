"""QA limits from a YAML/JSON file (``visclab qa --limits``)."""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import ValidationError

from visclab.documents import DocumentError, load_yaml, read_text
from visclab.formats.base import validation_problems
from visclab.formats.qa_limits import QaLimits
from visclab.qa.errors import QaError


def parse_limits(data: object, source: str) -> QaLimits:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise QaError(f"QA limits {source} must be a mapping of limit: value")
    try:
        return QaLimits.model_validate(data)
    except ValidationError as error:
        raise QaError(f"invalid QA limits in {source}: {validation_problems(error)}") from None


def load_limits(path: Path) -> QaLimits:
    try:
        data = load_yaml(read_text(path))
    except OSError as error:
        raise QaError(f"cannot read QA limits {path}: {error}") from None
    except DocumentError as error:
        raise QaError(f"invalid QA limits in {path}: {error}") from None
    except yaml.YAMLError as error:
        raise QaError(f"QA limits {path} are not valid YAML: {error}") from None
    return parse_limits(data, str(path))
