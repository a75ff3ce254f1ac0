"""Results as a QIF 3.0 document (ANSI/DMSC QIF 3.0: the Results and MeasurementResources
applications), the exchange format of metrology software.

What goes in: the measurement resources (this machine as a ``ParallelLinkCMM``, the probe as a
``SimpleTactileProbeSensor`` with its ball), every feature with its nominal (definition, nominal,
item) and as measured, every characteristic with its nominal, its tolerance when the program
gives one, the measured value with its combined standard uncertainty (QIF's
``combinedUncertainty``, k = 1) and the expanded U (k = 2) beside it, the verdict as the
characteristic's status (ISO 14253-1: pass, fail; inconclusive is INDETERMINATE), and the
traceability a lab files: program and its hash, part, serial number, operator, start and end,
machine file and calibration with their hashes, probe qualification, temperature.

Forms (flatness, roundness, ...) are QIF form characteristics only where the program tolerances
them (QIF's form characteristics need a tolerance zone); otherwise the form is the measured
feature's ``Form``. A program's geometric tolerances are QIF's own characteristics (Parallelism ...
Position, Coaxiality, Symmetry, SurfaceProfile) with their zone, material condition, zone shape and
datum reference frame: the program's datums are ``DatumDefinitions`` on their features' nominals,
each datum system a ``DatumReferenceFrame`` in order of precedence; a position's MMC/LMC bonus is its
measurement's ``Bonus``. A constructed feature (an intersection, a mid-plane, a best fit) is
characterised through the measured features it is made of. Positions along a nominal normal and a
cone's angles have no QIF characteristic of their own and are ``UserDefinedLinear``/
``UserDefinedAngular`` with ``WhatToMeasure`` saying what they are. Angles in degrees, lengths in mm (``FileUnits``).

Written with the standard library's ElementTree: QIF needs no more than elements in order.
"""

from __future__ import annotations

import uuid
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .. import __version__
from .kinds import KINDS
from .results import K95

NS = "http://qifstandards.org/xsd/qif3"
STATUS = {"pass": "PASS", "fail": "FAIL", "inconclusive": "INDETERMINATE", None: "NOT_ANALYZED"}
AXES = {"x": "XAXIS", "y": "YAXIS", "z": "ZAXIS"}

# QIF's form characteristics: they need a tolerance zone (the kinds name which of theirs are forms)
FORMS = ("Sphericity", "Circularity", "Cylindricity", "Flatness", "Straightness", "Conicity")
# a program's geometric tolerances (ISO 1101) as QIF names them; each to its datum reference frame
GEOMETRIC = {"parallelism": "Parallelism", "perpendicularity": "Perpendicularity", "angularity": "Angularity",
             "position": "Position", "coaxiality": "Coaxiality", "concentricity": "Concentricity",
             "symmetry": "Symmetry", "profile": "SurfaceProfile"}
ORIENTATION = ("Parallelism", "Perpendicularity", "Angularity")
MATERIAL = {"RFS": "REGARDLESS", "MMC": "MAXIMUM", "LMC": "LEAST"}
PRECEDENCE = ("PRIMARY", "SECONDARY", "TERTIARY")
CENTRES = ("sphere", "point")  # a Ø zone about a centre is spherical


def _num(v: float) -> str:
    """A decimal as xs:decimal wants it: every digit of the double, never an exponent."""
    return np.format_float_positional(float(v), unique=True, trim="-")


def _vec(v) -> str:
    return " ".join(_num(x) for x in np.asarray(v, dtype=float))


class _Doc:
    """The document under construction: ids handed out in order, elements in QIF's namespace."""

    def __init__(self):
        self.next_id = 0

    def id(self) -> str:
        self.next_id += 1
        return str(self.next_id)

    @staticmethod
    def sub(parent, tag: str, text=None, **attrib) -> ET.Element:
        e = ET.SubElement(parent, f"{{{NS}}}{tag}", {k: str(v) for k, v in attrib.items()})
        if text is not None:
            e.text = str(text)
        return e

    def ids(self, parent, tag: str, ids: list[str]) -> ET.Element:
        e = self.sub(parent, tag, n=len(ids))
        for i in ids:
            self.sub(e, "Id", i)
        return e

    def attributes(self, parent, pairs: list[tuple[str, str]]) -> None:
        a = self.sub(parent, "Attributes", n=len(pairs))
        for name, value in pairs:
            self.sub(a, "AttributeStr", name=name, value=value)


def _checked(doc: _Doc, item) -> None:
    mode = doc.sub(doc.sub(doc.sub(item, "DeterminationMode"), "Checked"), "CheckDetails")
    doc.sub(mode, "Measured")


def _children(doc, parent, items) -> None:
    """Elements from a kind's ``[(tag, value[, attributes])]``: numbers and vectors as QIF decimals."""
    for tag, value, *attrib in items:
        attrs = {k: _num(v) for k, v in (attrib[0] if attrib else {}).items()}
        if isinstance(value, list):
            _children(doc, doc.sub(parent, tag, **attrs), value)
        elif isinstance(value, str):
            doc.sub(parent, tag, value, **attrs)
        elif np.ndim(value) == 1:
            doc.sub(parent, tag, _vec(value), **attrs)
        else:
            doc.sub(parent, tag, _num(value), **attrs)


def _feature_measurement(doc, parent, fr, item_id, device_id) -> ET.Element:
    """A measured feature: its fitted geometry (form included); an undetermined one only names its item."""
    kind = KINDS[fr.feature.kind]
    m = doc.sub(parent, f"{kind.qif}FeatureMeasurement", id=doc.id())
    doc.sub(m, "FeatureItemId", item_id)
    doc.ids(m, "MeasurementDeviceIds", [device_id])
    if fr.fit is not None:
        _children(doc, m, kind.qif_measured(fr.fit))
    return m


def _characteristic_type(kind: str, row) -> str | None:
    """The QIF characteristic of a row, or None where QIF has none without a tolerance (a form)."""
    qtype = KINDS[kind].qif_characteristics.get(row.characteristic)
    if qtype in FORMS:
        return qtype if row.tolerance is not None else None
    return qtype or ("UserDefinedAngular" if row.unit == "deg" else "UserDefinedLinear")


def _tolerance(doc, d, row) -> None:
    lo, hi = row.tolerance
    t = doc.sub(d, "Tolerance")
    doc.sub(t, "MaxValue", _num(hi))
    doc.sub(t, "MinValue", _num(lo))
    doc.sub(t, "DefinedAsLimit", "false")  # limits of the deviation from the nominal


def _zone_shape(qtype: str, tol, kind: str) -> str | None:
    """The ZoneShape's child a geometric characteristic needs (None: QIF's has no ZoneShape)."""
    if qtype in ORIENTATION:
        return "DiametricalZone" if tol.diameter else "PlanarZone"
    if qtype in ("Position", "Concentricity", "Coaxiality"):
        if not tol.diameter:
            return "NonDiametricalZone"
        return "SphericalZone" if kind in CENTRES and qtype != "Coaxiality" else "DiametricalZone"
    return None


def _geometric_definition(doc, d, qtype: str, tol, kind: str, drf_id: str | None) -> None:
    """A geometric tolerance's feature control frame: its zone, datum reference frame, material
    condition and zone shape, in QIF's order."""
    doc.sub(d, "ToleranceValue", _num(tol.zone_mm))
    if drf_id is not None:
        doc.sub(d, "DatumReferenceFrameId", drf_id)
    if qtype in ORIENTATION or qtype == "Position":
        doc.sub(d, "MaterialCondition", MATERIAL[tol.material])
    shape = _zone_shape(qtype, tol, kind)
    if shape is not None:
        doc.sub(doc.sub(d, "ZoneShape"), shape)


def _datums(doc, definitions, frames, program, ids) -> dict:
    """The program's datums (labels, each on its feature's nominal) and one datum reference frame per
    datum system its tolerances name; returns ``{labels: frame id}``."""
    label_ids = {}
    for label, datum in program.datums.items():
        e = doc.sub(definitions, "DatumDefinition", id=doc.id())
        doc.sub(e, "DatumLabel", label)
        if ids.get(datum.feature):
            doc.ids(e, "FeatureNominalIds", ids[datum.feature])
        label_ids[label] = e.get("id")
    out = {}
    for system in dict.fromkeys(t.datums for t in program.geometric if t.datums):
        f = doc.sub(frames, "DatumReferenceFrame", id=doc.id())
        listed = doc.sub(f, "Datums", n=len(system))
        for k, label in enumerate(system):
            one = doc.sub(listed, "Datum")
            simple = doc.sub(one, "SimpleDatum")
            doc.sub(simple, "DatumDefinitionId", label_ids[label])
            doc.sub(simple, "MaterialModifier", "NONE")  # a datum feature regardless of its size
            doc.sub(simple, "ReferencedComponent", "ACTUAL")
            doc.sub(doc.sub(one, "Precedence"), "PrecedenceEnum", PRECEDENCE[k])
        doc.sub(f, "Name", "|".join(system))
        out[system] = f.get("id")
    return out


def _characteristic(doc, sections, qtype, row, feature_ids, device_id, planes: bool = False, geometric=None):
    """Definition, nominal, item and measurement of one row; ``feature_ids``: ``[(nominal id, item id,
    measurement id)]`` of the features it is of; ``geometric``: ``(Tolerance, feature kind, datum
    reference frame id or None)`` of a geometric tolerance's row."""
    defs, noms, items, meas = sections
    d = doc.sub(defs, f"{qtype}CharacteristicDefinition", id=doc.id())
    if geometric is not None:
        _geometric_definition(doc, d, qtype, *geometric)
    elif qtype in FORMS:
        doc.sub(d, "ToleranceValue", _num(row.tolerance[1]))
    else:
        if row.tolerance is not None:
            _tolerance(doc, d, row)
        else:
            doc.sub(d, "NonTolerance", "MEASURED")
        if qtype.startswith("UserDefined"):
            doc.sub(d, "WhatToMeasure", f"{row.characteristic}" + (f": {row.note}" if row.note else ""))
    n = doc.sub(noms, f"{qtype}CharacteristicNominal", id=doc.id())
    doc.sub(n, "CharacteristicDefinitionId", d.get("id"))
    doc.ids(n, "FeatureNominalIds", [f[0] for f in feature_ids])
    if qtype not in FORMS and geometric is None and row.nominal is not None:
        doc.sub(n, "TargetValue", _num(row.nominal))
    if qtype == "LinearCoordinate":
        doc.sub(n, "Direction", AXES[row.characteristic.split()[-1]])
    elif qtype == "DistanceBetween":
        doc.sub(n, "AnalysisMode", "ONEDIMENSIONAL" if planes else "THREEDIMENSIONAL")  # plane to plane: along a normal
    it = doc.sub(items, f"{qtype}CharacteristicItem", id=doc.id())
    doc.sub(it, "Name", f"{row.feature}: {row.label}")
    doc.ids(it, "FeatureItemIds", [f[1] for f in feature_ids])
    doc.ids(it, "MeasurementDeviceIds", [device_id])
    doc.sub(it, "CharacteristicNominalId", n.get("id"))
    m = doc.sub(meas, f"{qtype}CharacteristicMeasurement", id=doc.id())
    notes = [("expanded uncertainty U (k = 2)", f"{row.U95:.6g} {row.unit}" if row.U95 is not None else "not stated"),
             ("verdict (ISO 14253-1)", row.verdict or ("not measured" if row.measured is None else "no tolerance"))]
    doc.attributes(m, notes + ([("note", row.note)] if row.note else []))
    doc.sub(doc.sub(m, "Status"), "CharacteristicStatusEnum",
            "NOT_ANALYZED" if row.measured is None else STATUS[row.verdict])
    doc.sub(m, "CharacteristicItemId", it.get("id"))
    doc.ids(m, "FeatureMeasurementIds", [f[2] for f in feature_ids])
    if qtype == "LinearCoordinate":
        doc.sub(doc.sub(m, "TypeOfCoordinates"), "CoordinateEnum", "CARTESIAN_3D")
    if row.measured is not None:
        u = {} if row.U95 is None else {"combinedUncertainty": _num(row.U95 / K95)}
        doc.sub(m, "Value", _num(row.measured), **u)
        if geometric is not None and qtype == "Position" and row.tolerance[1] > geometric[0].zone_mm:
            doc.sub(m, "Bonus", _num(row.tolerance[1] - geometric[0].zone_mm))  # from the feature's size


def _overall(rows) -> str:
    verdicts = [r.verdict for r in rows]
    if "fail" in verdicts:
        return "FAIL"
    if any(r.measured is None for r in rows):
        return "NOT_MEASURED"
    if "inconclusive" in verdicts:
        return "UNKNOWN"  # ISO 14253-1: neither conformance nor nonconformance proven
    return "PASS" if "pass" in verdicts else "NOT_CALCULATED"


def document(res, machine) -> ET.ElementTree:
    """The QIF 3.0 document of measured results ``res`` (``run.Results`` with its ``header``)."""
    h = res.header
    features = res.part_features or res.features  # in the coordinates the rows are in
    doc = _Doc()
    root = ET.Element(f"{{{NS}}}QIFDocument", {"versionQIF": "3.0.0"})
    doc.sub(root, "QPId", uuid.uuid4())
    doc.sub(doc.sub(root, "Version"), "TimeCreated", h.ended)
    head = doc.sub(root, "Header")
    app = doc.sub(head, "Application")
    doc.sub(app, "Name", "microcmm")
    doc.sub(app, "Organization", f"microcmm {__version__}")
    doc.sub(head, "Description", f"{h.program}: results of {h.part or 'a part'} measured on {h.machine}"
            + (f" (INCOMPLETE: run {h.run} was {h.run_state}; results are partial)" if h.incomplete else ""))
    standard_id = doc.id()
    standard = doc.sub(doc.sub(root, "StandardsDefinitions", n=1), "Standard", id=standard_id)
    doc.sub(doc.sub(standard, "Organization"), "StandardsOrganizationEnum", "ISO")
    doc.sub(standard, "Designator", "1101")  # geometrical tolerancing: what the characteristics are
    doc.sub(standard, "Year", "2017")
    units = doc.sub(doc.sub(root, "FileUnits"), "PrimaryUnits")
    for tag, si, name, factor in (("AngularUnit", "radian", "degree", np.pi / 180),
                                  ("LinearUnit", "meter", "mm", 1e-3)):
        u = doc.sub(units, tag)
        doc.sub(u, "SIUnitName", si)
        doc.sub(u, "UnitName", name)
        doc.sub(doc.sub(u, "UnitConversion"), "Factor", _num(factor))
    datum_definitions, datum_frames = doc.sub(root, "DatumDefinitions"), doc.sub(root, "DatumReferenceFrames")
    device_id = _resources(doc, root, machine)

    feats = doc.sub(root, "Features")
    fdefs, fnoms, fitems = (doc.sub(feats, t, n=len(features)) for t in
                            ("FeatureDefinitions", "FeatureNominals", "FeatureItems"))
    ids = {}
    for fr in res.features:
        f, kind = fr.feature, KINDS[fr.feature.kind]
        nom = f.nominal if f.part_nominal is None else f.part_nominal  # in the coordinates the rows are in
        d = doc.sub(fdefs, f"{kind.qif}FeatureDefinition", id=doc.id())
        _children(doc, d, kind.qif_definition(nom))
        n = doc.sub(fnoms, f"{kind.qif}FeatureNominal", id=doc.id())
        doc.sub(n, "FeatureDefinitionId", d.get("id"))
        _children(doc, n, kind.qif_nominal(nom))
        item = doc.sub(fitems, f"{kind.qif}FeatureItem", id=doc.id())
        doc.sub(item, "FeatureNominalId", n.get("id"))
        doc.sub(item, "FeatureName", f.name)
        _checked(doc, item)
        ids[f.name] = [n.get("id"), item.get("id")]

    # a constructed feature (an intersection, a mid-plane, a best fit) is QIF's characteristic of the
    # measured features it is made of
    made = {c.name: c for c in res.program.constructions}

    def leaves(name):
        return [name] if name not in made else [x for p in made[name].parents for x in leaves(p)]

    members = {**{n: [n] for n in ids}, **{c: [n for n in dict.fromkeys(leaves(c)) if n in ids] for c in made}}
    drf_ids = _datums(doc, datum_definitions, datum_frames, res.program,
                      {n: [ids[x][0] for x in names] for n, names in members.items()})
    for e in (datum_definitions, datum_frames):
        e.set("n", str(len(e)))
        if not len(e):
            root.remove(e)
    tolerances = {(t.feature, t.label): t for t in res.program.geometric}

    chars = doc.sub(root, "Characteristics")
    doc.sub(chars, "FormalStandardId", standard_id)
    sections = [doc.sub(chars, t) for t in ("CharacteristicDefinitions", "CharacteristicNominals",
                                            "CharacteristicItems")]
    results = doc.sub(root, "Results")
    mset = doc.sub(results, "MeasurementResultsSet", n=1)
    mres = doc.sub(mset, "MeasurementResults", id=doc.id())
    doc.attributes(mres, _traceability(h, res.frame))
    trace = doc.sub(mres, "InspectionTraceability")
    doc.sub(trace, "ReportNumber", f"{h.program} {h.started}")
    doc.sub(trace, "InspectionStart", h.started)
    doc.sub(trace, "InspectionEnd", h.ended)
    doc.sub(doc.sub(trace, "InspectionOperator"), "Name", h.operator)
    doc.sub(mres, "ThisResultsInstanceQPId", uuid.uuid4())
    measured = doc.sub(mres, "MeasuredFeatures", n=len(features))
    for fr in features:
        m = _feature_measurement(doc, measured, fr, ids[fr.feature.name][1], device_id)
        ids[fr.feature.name].append(m.get("id"))
    cms = doc.sub(doc.sub(mres, "MeasuredCharacteristics"), "CharacteristicMeasurements")
    kinds = {fr.feature.name: fr.feature.kind for fr in res.features} | {c: made[c].kind for c in made if members[c]}
    derived = {d.name: d for d in res.program.derived}
    of = {n: [ids[x] for x in names] for n, names in members.items()}
    for row in res.rows:
        if row.feature not in kinds and row.feature not in derived:  # the alignment's rows: in the traceability
            continue
        if row.feature in derived:
            d = derived[row.feature]
            between = list({x[0]: x for n in d.features for x in of[n]}.values())  # each measured feature once
            _characteristic(doc, [*sections, cms], "DistanceBetween", row, between, device_id,
                            all(kinds[n] == "plane" for n in d.features))
            continue
        tol = tolerances.get((row.feature, row.characteristic))
        if tol is not None:
            geometric = (tol, kinds[row.feature], drf_ids.get(tol.datums))
            _characteristic(doc, [*sections, cms], GEOMETRIC[tol.characteristic], row, of[row.feature], device_id,
                            geometric=geometric)
            continue
        qtype = _characteristic_type(kinds[row.feature], row)
        if qtype is not None:
            _characteristic(doc, [*sections, cms], qtype, row, of[row.feature], device_id)
    for s in [*sections, cms]:
        s.set("n", str(len(s)))
    status = _overall(res.rows)
    if h.incomplete and status == "PASS":
        status = "UNKNOWN"  # what was not measured may not conform: a partial run proves no conformance
    doc.sub(doc.sub(mres, "InspectionStatus"), "InspectionStatusEnum", status)
    if h.serial:
        comp_id = doc.id()
        doc.ids(mres, "ActualComponentIds", [comp_id])
        comp = doc.sub(doc.sub(doc.sub(results, "ActualComponentSets", n=1), "ActualComponentSet", n=1),
                       "ActualComponent", id=comp_id)
        doc.sub(comp, "SerialNumber", h.serial)
        doc.sub(doc.sub(comp, "Status"), "InspectionStatusEnum", status)
    root.set("idMax", str(doc.next_id))
    ET.register_namespace("", NS)
    tree = ET.ElementTree(root)
    ET.indent(tree)
    return tree


def _resources(doc, root, machine) -> str:
    """This machine as a ParallelLinkCMM and its probe; returns the machine's id."""
    res = doc.sub(root, "MeasurementResources")
    devices = doc.sub(res, "MeasurementDevices", n=1)
    cmm = doc.sub(devices, "ParallelLinkCMM", id=doc.id())
    doc.sub(cmm, "Name", machine.name)
    doc.sub(cmm, "Description", machine.description or "tetrahedron parallel-kinematic micro-CMM")
    sensors = doc.sub(res, "DetachableSensors", n=1)
    probe = doc.sub(sensors, "SimpleTactileProbeSensor", id=doc.id())
    doc.sub(probe, "Name", machine.probe.model)
    doc.sub(probe, "Length", _num(machine.probe.stylus_length))
    doc.sub(doc.sub(probe, "TipEndGeometry"), "TipEndGeometryEnum", "SPHERE")
    doc.sub(probe, "TipEndDiameter", _num(machine.probe.ball_diameter))
    return cmm.get("id")


def _traceability(h, frame) -> list[tuple[str, str]]:
    cal = h.calibration
    cal_text = cal["state"] + "".join(f", {k} {cal[k]}" for k in ("method", "date", "base_sha256") if k in cal)
    part = [] if frame is None else [("part frame on the machine (part point p at R p + t, mm)",
                                      f"R {_vec(frame[0].ravel())}; t {_vec(frame[1])}")]
    return [*part, ("coordinates", h.coordinates), ("program", h.program), ("program file", h.program_file),
            ("program sha256", h.program_sha256),
            ("part", h.part or "—"), ("serial number", h.serial or "—"), ("machine file", h.machine_file),
            ("machine file sha256", h.machine_sha256), ("calibration", cal_text),
            ("probe qualification", h.probe["qualification"]), ("temperature", h.temperature),
            ("estimator", h.estimator), ("error budget", h.budget),
            ("decision rule", "ISO 14253-1: pass when deviation ± U lies inside the tolerance, fail when wholly "
                              "outside, otherwise inconclusive (INDETERMINATE)")]


def write(res, machine, path) -> str:
    """Write :func:`document` to ``path`` (UTF-8, with the XML declaration); returns the path."""
    document(res, machine).write(path, encoding="UTF-8", xml_declaration=True)
    return str(path)


def points_text(res, path) -> str:
    """The measured points as plain ``x y z i j k`` lines (mm; the nominal surface's outward normal
    at each point), one feature after another, each headed by a ``# feature`` comment."""
    lines = []
    for fr in res.features:
        lines.append(f"# {fr.feature.name} ({fr.feature.kind})")
        N = KINDS[fr.feature.kind].normals(fr.feature.nominal, fr.points) if len(fr.points) else np.zeros((0, 3))
        lines += [" ".join(f"{v:.6f}" for v in (*p, *n)) for p, n in zip(fr.points, N, strict=True)]
    Path(path).write_text("\n".join(lines) + "\n")
    return str(path)

