"""SSP 1.0 export of a case study: ``SystemStructure.ssd`` + both FMUs in one zip.

The .ssd has the two components with their connectors (an input nothing drives, the
plant's f_ext, left out: it holds its start 0), the name-to-name connections,
the case's parameter bindings, an OSP ``StepSizeHint`` of T_s for the controller over a
``FixedStepAlgorithm`` base step of h_plant (OSP libcosim), and an OMSimulator
``FixedStepMaster`` annotation.  A master that steps the components in parallel and
exchanges values afterwards (libcosim) hands each new torque to the plant one
controller step late; the default fast gains are designed to tolerate that delay
(see the README), and tests/test_ssp.py runs the exported file in libcosim.

Either FMI edition: FMI 3.0 FMUs are carried as they are, their connectors named by
their (array) variables and typed in SSP 1.0's names (Float64: Real, Int32: Integer);
a parameter binding of an array element keeps the element's name (``p_goal[1]``); the
controller's Clock is no connector (SSP 1.0 has no clocks).
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Dict
from xml.etree import ElementTree as ET

from fmpy import read_model_description

from .outputs import replace_file
from .values import parse_value

__all__ = ["export_ssp"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "https://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)


def _q(tag: str) -> str:
    prefix, name = tag.split(":")
    return f"{{{NS[prefix]}}}{name}"


#: FMI 3.0 type -> SSP 1.0 connector type (FMI 2.0's names are SSP 1.0's)
_SSP_TYPES = {"Float64": "Real", "Int32": "Integer"}


def _types(md) -> Dict[str, str]:
    """name -> SSP 1.0 type of every variable, and of every element x[i] / x[i,j] of an
    FMI 3.0 array x (the names the parameter sets use)."""
    out = {}
    for v in md.modelVariables:
        if v.type == "Clock":
            continue
        t = _SSP_TYPES.get(v.type, v.type)
        out[v.name] = t
        shape = [int(d.start) for d in (getattr(v, "dimensions", None) or [])]
        if len(shape) == 1:
            out.update({f"{v.name}[{i}]": t for i in range(1, shape[0] + 1)})
        elif len(shape) == 2:
            out.update({f"{v.name}[{i},{j}]": t for i in range(1, shape[0] + 1)
                        for j in range(1, shape[1] + 1)})
    return out


def _component(parent, name, source, md, params: Dict[str, object], step_hint=None,
               driven=()):
    """The component ``name`` with its outputs and the inputs in ``driven`` (those a
    connection drives) as connectors."""
    comp = ET.SubElement(parent, _q("ssd:Component"), name=name, source=source,
                         type="application/x-fmu-sharedlibrary")
    conns = ET.SubElement(comp, _q("ssd:Connectors"))
    for v in md.modelVariables:
        if v.causality == "output" or (v.causality == "input" and v.name in driven):
            c = ET.SubElement(conns, _q("ssd:Connector"), name=v.name, kind=v.causality)
            ET.SubElement(c, _q(f"ssc:{_SSP_TYPES.get(v.type, v.type)}"))
    if params:
        types = _types(md)
        pb = ET.SubElement(ET.SubElement(comp, _q("ssd:ParameterBindings")),
                           _q("ssd:ParameterBinding"))
        ps = ET.SubElement(ET.SubElement(pb, _q("ssd:ParameterValues")),
                           _q("ssv:ParameterSet"), version="1.0", name=f"{name}_parameters")
        plist = ET.SubElement(ps, _q("ssv:Parameters"))
        for pname, value in params.items():
            t = types[pname]
            x = parse_value(t, pname, value)             # e.g. the CLI's "false": False
            text = str(x).lower() if t == "Boolean" else repr(x)
            ET.SubElement(ET.SubElement(plist, _q("ssv:Parameter"), name=pname),
                          _q(f"ssv:{t}"), value=text)
    if step_hint is not None:
        ann = ET.SubElement(ET.SubElement(comp, _q("ssd:Annotations")), _q("ssc:Annotation"),
                            type="com.opensimulationplatform")
        ET.SubElement(ann, _q("osp:StepSizeHint"), value=repr(float(step_hint)))
    return comp


def export_ssp(out_file: Path, plant_fmu: Path, controller_fmu: Path,
               plant_params: Dict[str, object], controller_params: Dict[str, object],
               name: str = "flexarm", h_plant: float = 1e-3, T_s: float = 0.005,
               stop_time: float = 10.0) -> Path:
    """Write the .ssp archive (into a temporary file beside it, renamed over it at the
    end: never half written); returns its path."""
    mp, mc = read_model_description(str(plant_fmu)), read_model_description(str(controller_fmu))
    root = ET.Element(_q("ssd:SystemStructureDescription"), name=name, version="1.0")
    system = ET.SubElement(root, _q("ssd:System"), name=name,
                           description="flexible two-link arm with the composite "
                           "force/position controller (Siciliano & Villani 2000)")
    elements = ET.SubElement(system, _q("ssd:Elements"))
    outs_p = {v.name for v in mp.modelVariables if v.causality == "output"}
    outs_c = {v.name for v in mc.modelVariables if v.causality == "output"}
    # an input no connection drives (the plant's f_ext, a disturbance) is left out: the
    # FMU holds its start value 0, and fmpy's simulate_ssp would wire an unconnected
    # input connector to the source of the input listed before it (measured: f_ext got
    # tau[2]); libcosim refuses connections from a system-level connector
    _component(elements, "plant", "resources/FlexArmPlant.fmu", mp, plant_params,
               driven=outs_c)
    _component(elements, "controller", "resources/CompositeController.fmu", mc,
               controller_params, step_hint=T_s, driven=outs_p)
    connections = ET.SubElement(system, _q("ssd:Connections"))
    for src, dst, md, outs in (("plant", "controller", mc, outs_p),
                               ("controller", "plant", mp, outs_c)):
        for v in md.modelVariables:
            if v.causality == "input" and v.name in outs:
                ET.SubElement(connections, _q("ssd:Connection"), startElement=src,
                              startConnector=v.name, endElement=dst, endConnector=v.name)
    ann = ET.SubElement(ET.SubElement(system, _q("ssd:Annotations")), _q("ssc:Annotation"),
                        type="org.openmodelica")
    info = ET.SubElement(ET.SubElement(ann, _q("oms:Annotations")),
                         _q("oms:SimulationInformation"))
    ET.SubElement(info, _q("oms:FixedStepMaster"), description="oms-ma",
                  stepSize=repr(float(h_plant)), absoluteTolerance="0.0001",
                  relativeTolerance="0.0001")
    exp = ET.SubElement(root, _q("ssd:DefaultExperiment"), startTime="0.0",
                        stopTime=repr(float(stop_time)))
    ann = ET.SubElement(ET.SubElement(exp, _q("ssd:Annotations")), _q("ssc:Annotation"),
                        type="com.opensimulationplatform")
    algo = ET.SubElement(ann, _q("osp:Algorithm"))
    ET.SubElement(algo, _q("osp:FixedStepAlgorithm"), baseStepSize=repr(float(h_plant)))
    ET.indent(root)
    out_file = Path(out_file)
    out_file.parent.mkdir(parents=True, exist_ok=True)

    def write(tmp):
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd",
                       ET.tostring(root, encoding="utf-8", xml_declaration=True))
            z.write(plant_fmu, "resources/FlexArmPlant.fmu")
            z.write(controller_fmu, "resources/CompositeController.fmu")
    return replace_file(out_file, write)          # whole or not at all
