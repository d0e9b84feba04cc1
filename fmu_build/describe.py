"""Generate modelDescription files: FMI 2.0 / 3.0 co-simulation from a variable table, and the
FMI 2.0 Model Exchange description of a model from its co-simulation one.

``python -m fmu_build.describe MODEL`` (re)writes, in ``fmu_build/models/MODEL/``:

- ``FMI2.xml`` and ``FMI3.xml`` when the folder has ``variables.toml`` (TwoTrack; SingleTrack's
  co-simulation descriptions are hand-written and left alone),
- ``FMI2ME.xml`` when it has ``me.toml``: the FMI 2.0 description with ``<ModelExchange>`` in
  place of ``<CoSimulation>``, ``numberOfEventIndicators``, one ``der(x)`` local per continuous
  state (value reference ``DER_VR_BASE + i``, answered by the glue), a ``<name>`` local at
  ``STATE_VR_BASE + i`` for a state that is no model variable, and ``<Derivatives>`` /
  ``<InitialUnknowns>`` in the model structure.

The build reads only the generated files; ``tests/test_model_exchange.py`` checks they are up to
date with their sources.

``variables.toml``: ``[model]`` (name, token, description) and ``[[variable]]`` rows with name,
vr, causality (input / output / parameter), variability (continuous / tunable / fixed), type
(Real or Boolean), unit, start, description. ``me.toml``: ``states`` (names in state order) and
``event_indicators`` (count).
"""

from __future__ import annotations

import argparse
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape, quoteattr

from fmu_build.table import DER_VR_BASE, MODELS_DIR, STATE_VR_BASE

_HEADER = '<?xml version="1.0" encoding="UTF-8"?>\n'
_UNITS = {
    "rad": 'rad="1"', "m/s2": 'm="1" s="-2"', "1": "", "m": 'm="1"', "m/s": 'm="1" s="-1"',
    "rad/s": 'rad="1" s="-1"', "N": 'kg="1" m="1" s="-2"', "kg": 'kg="1"',
    "kg.m2": 'kg="1" m="2"', "N/rad": 'kg="1" m="1" s="-2" rad="-1"', "s": 's="1"',
    "N.m/rad": 'kg="1" m="2" s="-2" rad="-1"', "1/rad": 'rad="-1"',
}


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(float(v)).removesuffix(".0") if isinstance(v, float | int) else str(v)


def _unit_block(units: list[str]) -> str:
    rows = "".join(f'    <Unit name="{u}"><BaseUnit {_UNITS[u]}/></Unit>\n'.replace(
        "<BaseUnit />", "<BaseUnit/>") for u in units)
    return f"  <UnitDefinitions>\n{rows}  </UnitDefinitions>\n"


_LOG = ('  <LogCategories>\n'
        '    <Category name="logStatusError" description="errors, e.g. an invalid parameter '
        '(always logged)"/>\n'
        '    <Category name="logStatusWarning" description="warnings"/>\n'
        '  </LogCategories>\n'
        '  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.02"/>\n')


def _initial(v: dict[str, Any]) -> str:
    return {"output": ' initial="calculated"', "parameter": ' initial="exact"'}.get(
        v["causality"], "")


def fmi2_cs(spec: dict[str, Any]) -> str:
    """FMI 2.0 co-simulation description of a ``variables.toml`` table."""
    m, variables = spec["model"], spec["variable"]
    units = sorted({v["unit"] for v in variables if v.get("unit")}, key=list(_UNITS).index)
    out = [_HEADER,
           f'<fmiModelDescription fmiVersion="2.0" modelName="{m["name"]}" guid="{m["token"]}"\n'
           f'  description={quoteattr(m["description"])}\n'
           '  generationTool="gcmpc-fmu fmu_build" author="gcmpc-fmu" version="0.1.0" '
           'license="BSD-3-Clause"\n'
           '  variableNamingConvention="flat" numberOfEventIndicators="0">\n'
           f'  <CoSimulation modelIdentifier="{m["name"]}" '
           'canHandleVariableCommunicationStepSize="true"\n'
           '    canGetAndSetFMUstate="true" canSerializeFMUstate="true" '
           'canNotUseMemoryManagementFunctions="true"\n'
           '    canInterpolateInputs="false" maxOutputDerivativeOrder="0" '
           'canRunAsynchronuously="false"\n'
           '    canBeInstantiatedOnlyOncePerProcess="false" '
           'providesDirectionalDerivative="false">\n'
           '    <SourceFiles>\n      <File name="fmi2Functions.c"/>\n'
           '      <File name="cosimulation.c"/>\n      <File name="model.c"/>\n'
           '    </SourceFiles>\n  </CoSimulation>\n', _unit_block(units), _LOG,
           "  <ModelVariables>\n"]
    outputs = []
    for i, v in enumerate(variables, start=1):
        if v["causality"] == "output":
            outputs.append(i)
        typ = v.get("type", "Real")
        attrs = f' unit="{v["unit"]}"' if typ == "Real" and v.get("unit") else ""
        if "start" in v:
            attrs += f' start="{_fmt(v["start"])}"'
        out.append(f'    <!-- index {i} -->\n'
                   f'    <ScalarVariable name="{v["name"]}" valueReference="{v["vr"]}" '
                   f'description={quoteattr(v["description"])} causality="{v["causality"]}" '
                   f'variability="{v["variability"]}"{_initial(v)}>\n'
                   f'      <{typ}{attrs}/>\n    </ScalarVariable>\n')
    out.append("  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n")
    out += [f'      <Unknown index="{i}"/>\n' for i in outputs]
    out.append("    </Outputs>\n    <InitialUnknowns>\n")
    out += [f'      <Unknown index="{i}"/>\n' for i in outputs]
    out.append("    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>\n")
    return "".join(out)


def fmi3_cs(spec: dict[str, Any]) -> str:
    """FMI 3.0 co-simulation description of a ``variables.toml`` table."""
    m, variables = spec["model"], spec["variable"]
    units = sorted({v["unit"] for v in variables if v.get("unit")}, key=list(_UNITS).index)
    out = [_HEADER,
           f'<fmiModelDescription fmiVersion="3.0" modelName="{m["name"]}" '
           f'instantiationToken="{m["token"]}"\n'
           f'  description={quoteattr(m["description"])}\n'
           '  generationTool="gcmpc-fmu fmu_build" author="gcmpc-fmu" version="0.1.0" '
           'license="BSD-3-Clause"\n  variableNamingConvention="flat">\n'
           f'  <CoSimulation modelIdentifier="{m["name"]}" '
           'canHandleVariableCommunicationStepSize="true"\n'
           '    canGetAndSetFMUState="true" canSerializeFMUState="true" '
           'canReturnEarlyAfterIntermediateUpdate="false"\n'
           '    hasEventMode="false" providesIntermediateUpdate="false" '
           'maxOutputDerivativeOrder="0"\n'
           '    canBeInstantiatedOnlyOncePerProcess="false" '
           'providesDirectionalDerivatives="false" providesAdjointDerivatives="false"/>\n',
           _unit_block(units), _LOG, "  <ModelVariables>\n",
           '    <Float64 name="time" valueReference="0" causality="independent" '
           'variability="continuous" unit="s" description="simulation time"/>\n']
    outputs = []
    for v in variables:
        typ = "Boolean" if v.get("type") == "Boolean" else "Float64"
        if v["causality"] == "output":
            outputs.append(v["vr"])
        attrs = ""
        if typ == "Float64" and v.get("unit"):
            attrs += f' unit="{v["unit"]}"'
        if "start" in v:
            attrs += f' start="{_fmt(v["start"])}"'
        out.append(f'    <{typ} name="{v["name"]}" valueReference="{v["vr"]}" '
                   f'description={quoteattr(v["description"])} causality="{v["causality"]}" '
                   f'variability="{v["variability"]}"{_initial(v)}{attrs}/>\n')
    out.append("  </ModelVariables>\n  <ModelStructure>\n")
    out += [f'    <Output valueReference="{vr}"/>\n' for vr in outputs]
    out += [f'    <InitialUnknown valueReference="{vr}"/>\n' for vr in outputs]
    out.append("  </ModelStructure>\n</fmiModelDescription>\n")
    return "".join(out)


def fmi2_me(cs_xml: str, states: list[str], n_event_indicators: int) -> str:
    """The FMI 2.0 Model Exchange description derived from a co-simulation one (see module doc)."""
    root = ET.fromstring(cs_xml)
    name = root.get("modelName", "")
    cs = root.find("CoSimulation")
    if cs is None:
        raise ValueError(f"{name}: the FMI 2 description has no CoSimulation element")
    variables = root.find("ModelVariables")
    assert variables is not None
    by_name = {v.get("name"): i for i, v in enumerate(variables, start=1)}
    rows: list[str] = []
    next_index = len(variables) + 1
    state_index: list[int] = []
    for i, s in enumerate(states):
        if s in by_name:
            state_index.append(by_name[s])
            continue
        rows.append(f'    <!-- index {next_index} -->\n'
                    f'    <ScalarVariable name="{s}" valueReference="{STATE_VR_BASE + i}" '
                    f'description="continuous state {i} (not otherwise a model variable)" '
                    'causality="local" variability="continuous" initial="calculated">\n'
                    '      <Real/>\n    </ScalarVariable>\n')
        state_index.append(next_index)
        next_index += 1
    der_index: list[int] = []
    for i, s in enumerate(states):
        rows.append(f'    <!-- index {next_index} -->\n'
                    f'    <ScalarVariable name="der({s})" valueReference="{DER_VR_BASE + i}" '
                    f'description="time derivative of {escape(s)}" causality="local" '
                    'variability="continuous" initial="calculated">\n'
                    f'      <Real derivative="{state_index[i]}"/>\n    </ScalarVariable>\n')
        der_index.append(next_index)
        next_index += 1
    text = cs_xml
    start, end = text.index("  <CoSimulation"), text.index("</CoSimulation>") + len(
        "</CoSimulation>\n")
    me = (f'  <ModelExchange modelIdentifier="{name}" completedIntegratorStepNotNeeded="false"\n'
          '    canGetAndSetFMUstate="true" canSerializeFMUstate="true" '
          'canNotUseMemoryManagementFunctions="true"\n'
          '    canBeInstantiatedOnlyOncePerProcess="false" '
          'providesDirectionalDerivative="false">\n'
          '    <SourceFiles>\n      <File name="fmi2Functions.c"/>\n'
          '      <File name="cosimulation.c"/>\n      <File name="model.c"/>\n'
          '    </SourceFiles>\n  </ModelExchange>\n')
    text = text[:start] + me + text[end:]
    text = text.replace('numberOfEventIndicators="0"',
                        f'numberOfEventIndicators="{n_event_indicators}"', 1)
    text = text.replace("inside each communication step", "inside each communication step of "
                        "the co-simulation build; this Model Exchange build is integrated by the "
                        "importer (h_int unused)", 1)
    text = text.replace("  </ModelVariables>", "".join(rows) + "  </ModelVariables>", 1)
    outputs = [int(u.get("index", "0")) for u in root.find("ModelStructure/Outputs") or []]
    initial = sorted(set(outputs) | set(state_index) | set(der_index))
    ms_start = text.index("    <InitialUnknowns>")
    ms_end = text.index("</InitialUnknowns>\n") + len("</InitialUnknowns>\n")
    block = ("    <Derivatives>\n" + "".join(f'      <Unknown index="{i}"/>\n' for i in der_index)
             + "    </Derivatives>\n    <InitialUnknowns>\n"
             + "".join(f'      <Unknown index="{i}"/>\n' for i in initial)
             + "    </InitialUnknowns>\n")
    text = text[:ms_start] + block + text[ms_end:]
    return text.replace(_HEADER, _HEADER + "<!-- generated by python -m fmu_build.describe from "
                        "FMI2.xml and me.toml: do not edit -->\n", 1)


def generate(model: str, models_dir: Path = MODELS_DIR) -> dict[str, str]:
    """The generated descriptions of ``model`` as ``{file name: text}`` (nothing is written)."""
    folder = models_dir / model
    files: dict[str, str] = {}
    table = folder / "variables.toml"
    if table.is_file():
        spec = tomllib.loads(table.read_text())
        files["FMI2.xml"] = fmi2_cs(spec)
        files["FMI3.xml"] = fmi3_cs(spec)
    me = folder / "me.toml"
    if me.is_file():
        cfg = tomllib.loads(me.read_text())
        cs = files.get("FMI2.xml") or (folder / "FMI2.xml").read_text()
        files["FMI2ME.xml"] = fmi2_me(cs, list(cfg["states"]), int(cfg["event_indicators"]))
    return files


def main(argv: list[str] | None = None) -> int:
    """Write the generated descriptions of the named models (default: all)."""
    from fmu_build.table import MODELS

    ap = argparse.ArgumentParser(prog="python -m fmu_build.describe", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="*", default=list(MODELS))
    args = ap.parse_args(argv)
    for model in args.models:
        for name, text in generate(model).items():
            path = MODELS_DIR / model / name
            path.write_text(text)
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
