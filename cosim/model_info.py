"""What the master reads from an FMU's modelDescription (:func:`model_info`,
once per file version): the model's identity and its variables."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from fmpy import read_model_description

# FMI 3.0 type names as the FMI 2.0 ones the master speaks (the same C types).
_FMI2_TYPE = {"Float64": "Real", "Int32": "Integer"}


@dataclass(frozen=True)
class Variable:
    """What the master needs to know about one model variable."""

    name: str
    value_reference: int
    type: str            # "Real" | "Integer" | "Boolean" | "String" | "Enumeration"
    causality: str
    variability: str
    unit: Optional[str]
    start: Optional[str]
    minimum: Optional[float]
    maximum: Optional[float]
    description: str
    dependencies: Optional[tuple[str, ...]]  # outputs only: None = unknown (all inputs)
    # outputs only, from ModelStructure/InitialUnknowns: what the value after
    # initialization depends on (None = not listed there, or no dependencies
    # attribute: unknown)
    initial_dependencies: Optional[tuple[str, ...]] = None


@dataclass
class ModelInfo:
    """A parsed modelDescription: the model's name and its variables by name."""

    path: Path
    model_name: str
    model_identifier: str
    guid: str
    description: str
    variables: dict[str, Variable]
    fmi_version: str = "2.0"

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == causality]


_MODEL_CACHE: dict[tuple, ModelInfo] = {}


def file_key(path: Path) -> tuple:
    """Identity of one version of the file at ``path``: resolved path, mtime, size."""
    stat = path.stat()
    return (str(path.resolve()), stat.st_mtime_ns, stat.st_size)


def model_info(path: str | Path) -> ModelInfo:
    """Read (once per file version) the modelDescription of the FMU at ``path``."""
    path = Path(path)
    key = file_key(path)
    if key not in _MODEL_CACHE:
        md = read_model_description(str(path))
        if md.coSimulation is None:
            raise ValueError(f"{path}: not a co-simulation FMU")
        variables = {}
        for sv in md.modelVariables:
            if sv.causality == "independent":   # FMI 3.0's time: the master's own clock
                continue
            variables[sv.name] = Variable(
                sv.name, sv.valueReference, _FMI2_TYPE.get(sv.type, sv.type), sv.causality, sv.variability,
                sv.unit or (sv.declaredType.unit if sv.declaredType is not None else None),
                sv.start, _float_or_none(sv.min), _float_or_none(sv.max),
                sv.description or "", None)
        for unknown in md.outputs:
            sv = unknown.variable
            deps = (None if unknown.dependencies is None
                    else tuple(d.name for d in unknown.dependencies))
            v = variables[sv.name]
            variables[sv.name] = Variable(**{**v.__dict__, "dependencies": deps})
        for unknown in md.initialUnknowns:
            sv = unknown.variable
            if sv.name in variables and unknown.dependencies is not None:
                v = variables[sv.name]
                variables[sv.name] = Variable(**{**v.__dict__, "initial_dependencies": tuple(
                    d.name for d in unknown.dependencies)})
        _MODEL_CACHE[key] = ModelInfo(path, md.modelName, md.coSimulation.modelIdentifier,
                                      md.guid, md.description or "", variables, md.fmiVersion)
    return _MODEL_CACHE[key]


def _float_or_none(value) -> Optional[float]:
    return None if value is None else float(value)
