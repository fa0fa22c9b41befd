"""The mission metadata an OG1 file needs, from the ``--meta`` TOML, checked key by key.

OceanGliders 1.0 (OG1) makes some global attributes and variables mandatory that no navigation
log holds: the platform (serial number, model, WMO id), the deployment (time, position, data
mode), the principal investigator and the operating institution. The user writes them once in a
TOML file (layout in ``TEMPLATE``); each missing or mistyped one is refused by its name.
"""

from __future__ import annotations

import datetime as dt
import logging
from dataclasses import dataclass, field

from gins.errors import InputError
from gins.profile import show_value

log = logging.getLogger("gins")

# OG1 data modes (vocabularyCollection/data_mode.md)
DATA_MODES = {"R": "real time", "P": "provisional", "A": "real-time adjusted", "D": "delayed mode",
              "M": "mixed"}
PI_ROLES = ("pi", "principal investigator")

# global attributes gins derives (from the data or the tables above); [attributes] may not set them
DERIVED_ATTRIBUTES = frozenset({
    "id", "start_date", "date_created", "featureType", "Conventions", "contributor_name",
    "contributor_email", "contributor_id", "contributor_role", "contributor_role_vocabulary",
    "contributing_institutions", "contributing_institutions_role",
    "contributing_institutions_role_vocabulary", "contributing_institutions_vocabulary",
    "geospatial_lat_min", "geospatial_lat_max", "geospatial_lon_min", "geospatial_lon_max",
    "geospatial_vertical_min", "geospatial_vertical_max", "time_coverage_start", "time_coverage_end",
})

TEMPLATE = '''\
[platform]
serial_number = "sg167"            # PLATFORM_SERIAL_NUMBER: maker prefix + number (sg, unit_, sea, sp)
model = "Kongsberg Maritime Seaglider M1 glider"   # PLATFORM_MODEL
wmo_identifier = ""                # WMO_IDENTIFIER ("" when the glider has none)

[deployment]
time = 2019-08-12T10:03:00Z        # DEPLOYMENT_TIME and start_date (UTC, or with an offset)
latitude = 47.7                    # DEPLOYMENT_LATITUDE [deg north]
longitude = -125.4                 # DEPLOYMENT_LONGITUDE [deg east]
data_mode = "D"                    # R, P, A, D or M

[[contributors]]                   # at least the PI
name = "Jane Doe"
email = "jane.doe@example.org"
role = "PI"
role_vocabulary = "http://vocab.nerc.ac.uk/collection/W08/current/CONT0004/"

[[institutions]]                   # at least the operator
name = "Example Oceanographic Institute"
role = "Operator"
role_vocabulary = "http://vocab.nerc.ac.uk/collection/W08/current/CONT0003/"
'''


@dataclass
class Person:
    name: str
    role: str
    role_vocabulary: str
    email: str = ""
    id: str = ""


@dataclass
class Institution:
    name: str
    role: str
    role_vocabulary: str
    vocabulary: str = ""


@dataclass
class Og1Meta:
    """What the ``--meta`` TOML says, checked."""

    serial_number: str
    model: str
    wmo_identifier: str
    deployment_time: dt.datetime          # UTC, aware
    deployment_latitude: float            # deg
    deployment_longitude: float           # deg
    data_mode: str
    contributors: list[Person]
    institutions: list[Institution]
    platform_optional: dict = field(default_factory=dict)   # name, maker, ..., depth_rating
    attributes: dict = field(default_factory=dict)          # further global attributes

    @property
    def start_date(self) -> str:
        """The deployment time as OG1 writes dates: YYYYmmddTHHMMss (UTC)."""
        return self.deployment_time.strftime("%Y%m%dT%H%M%S")

    @property
    def trajectory(self) -> str:
        """TRAJECTORY: <platform_serial>_<start_date>."""
        return f"{self.serial_number}_{self.start_date}"

    @property
    def id(self) -> str:
        """The global ``id`` and file stem: <platform_serial>_<start_date>_<data_mode>."""
        return f"{self.trajectory}_{self.data_mode}"


# key -> (type name, python types, OG1 name) for the plain tables
_PLATFORM = {
    "serial_number": ("a string", str, "PLATFORM_SERIAL_NUMBER", True),
    "model": ("a string", str, "PLATFORM_MODEL", True),
    "wmo_identifier": ("a string", str, "WMO_IDENTIFIER", True),
    "model_vocabulary": ("a string", str, "PLATFORM_MODEL:platform_model_vocabulary", False),
    "name": ("a string", str, "PLATFORM_NAME", False),
    "maker": ("a string", str, "PLATFORM_MAKER", False),
    "maker_vocabulary": ("a string", str, "PLATFORM_MAKER:platform_maker_vocabulary", False),
    "depth_rating": ("an integer", int, "PLATFORM_DEPTH_RATING", False),
    "firmware_version": ("a string", str, "GLIDER_FIRMWARE_VERSION", False),
    "landstation_version": ("a string", str, "LANDSTATION_VERSION", False),
    "battery_type": ("a string", str, "BATTERY_TYPE", False),
    "battery_pack": ("a string", str, "BATTERY_PACK", False),
    "telecom_type": ("a string", str, "TELECOM_TYPE", False),
    "tracking_system": ("a string", str, "TRACKING_SYSTEM", False),
}
_DEPLOYMENT = {
    "time": ("a date-time with a time zone", dt.datetime, "DEPLOYMENT_TIME", True),
    "latitude": ("a number", (int, float), "DEPLOYMENT_LATITUDE", True),
    "longitude": ("a number", (int, float), "DEPLOYMENT_LONGITUDE", True),
    "data_mode": ("a string", str, "the data mode of id", True),
}
_PERSON = {
    "name": ("a string", str, "contributor_name", True),
    "role": ("a string", str, "contributor_role", True),
    "role_vocabulary": ("a string", str, "contributor_role_vocabulary", True),
    "email": ("a string", str, "contributor_email", False),
    "id": ("a string", str, "contributor_id", False),
}
_INSTITUTION = {
    "name": ("a string", str, "contributing_institutions", True),
    "role": ("a string", str, "contributing_institutions_role", True),
    "role_vocabulary": ("a string", str, "contributing_institutions_role_vocabulary", True),
    "vocabulary": ("a string", str, "contributing_institutions_vocabulary", False),
}
_TOP = ("platform", "deployment", "contributors", "institutions", "attributes")


def _table(doc: dict, name: str, source: str) -> dict:
    if name not in doc:
        raise InputError(f"{source}: lacks the table [{name}] (OG1 mandatory metadata; see gins export og1 --help)")
    t = doc[name]
    if not isinstance(t, dict):
        raise InputError(f"{source}: {name} must be a table [{name}]")
    return t


def _fields(t: dict, schema: dict, where: str, source: str, unknown: list[str]) -> dict:
    """The keys of table ``t`` (called ``where`` in messages), typed as ``schema`` says; the keys it
    does not know go into ``unknown``."""
    out = {}
    for key, (tname, types, og1, required) in schema.items():
        if key not in t:
            if required:
                raise InputError(f"{source}: lacks {where}.{key} ({og1}, mandatory in OG1)")
            continue
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, types):
            raise InputError(f"{source}: {where}.{key} must be {tname}, not {_kind(v)}")
        if types is str:
            v = v.strip()
            if required and not v and key != "wmo_identifier":
                raise InputError(f"{source}: {where}.{key} is empty ({og1}, mandatory in OG1)")
        out[key] = v
    unknown.extend(f"{where}.{key}" for key in t if key not in schema)
    return out


def _kind(v) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, dt.datetime):
        return "a date-time without a time zone" if v.tzinfo is None else "a date-time"
    if isinstance(v, dt.date):
        return "a date"
    if isinstance(v, dt.time):
        return "a time of day"
    return {str: "a string", int: "an integer", float: "a number", list: "an array",
            dict: "a table"}.get(type(v), type(v).__name__)


def _no_comma(v: str, where: str, source: str) -> None:
    if "," in v:
        raise InputError(f"{source}: {where} = {v!r} holds a comma, which OG1 uses to separate entries; "
                         "write it without one")


def _array_of_tables(doc: dict, name: str, source: str) -> list[dict]:
    if name not in doc:
        return []
    a = doc[name]
    if not isinstance(a, list) or not all(isinstance(x, dict) for x in a):
        raise InputError(f"{source}: {name} must be an array of tables [[{name}]]")
    return a


def validate(doc: dict, source: str) -> Og1Meta:
    """Check a parsed ``--meta`` TOML document; an ``InputError`` naming ``source`` and the first
    missing or mistyped key otherwise."""
    unknown = [key for key in doc if key not in _TOP]
    plat = _fields(_table(doc, "platform", source), _PLATFORM, "platform", source, unknown)
    dep = _fields(_table(doc, "deployment", source), _DEPLOYMENT, "deployment", source, unknown)

    t = dep["time"]
    if t.tzinfo is None:
        raise InputError(f"{source}: deployment.time must be a date-time with a time zone "
                         "(e.g. 2019-08-12T10:03:00Z), not a date-time without one")
    t = t.astimezone(dt.UTC)
    lat, lon = dep["latitude"], dep["longitude"]   # checked before float(): TOML's integers are unbounded
    if not -90 <= lat <= 90:
        raise InputError(f"{source}: deployment.latitude = {show_value(lat)}: must be within [-90, 90] deg")
    if not -180 <= lon <= 180:
        raise InputError(f"{source}: deployment.longitude = {show_value(lon)}: must be within [-180, 180] deg")
    lat, lon = float(lat), float(lon)
    mode = dep["data_mode"]
    if mode not in DATA_MODES:
        raise InputError(f"{source}: deployment.data_mode = {mode!r}: must be one of "
                         + ", ".join(f"{k} ({v})" for k, v in DATA_MODES.items()))
    serial = plat["serial_number"]
    if any(c.isspace() or c in "/\\" for c in serial):
        raise InputError(f"{source}: platform.serial_number = {serial!r}: no spaces or slashes (it names the "
                         "trajectory and the file)")

    people = []
    for i, p in enumerate(_array_of_tables(doc, "contributors", source)):
        f = _fields(p, _PERSON, f"contributors[{i}]", source, unknown)
        for k in ("name", "role", "email"):
            if k in f:
                _no_comma(f[k], f"contributors[{i}].{k}", source)
        people.append(Person(**f))
    pis = [p for p in people if p.role.lower() in PI_ROLES]
    if not pis:
        raise InputError(f"{source}: lacks a [[contributors]] entry with role = \"PI\" (the principal "
                         "investigator's name, email and role_vocabulary are mandatory in OG1)")
    for p in pis:
        if not p.email:
            raise InputError(f"{source}: lacks the PI's email (contributors entry {p.name!r}: email; "
                             "contributor_email, mandatory in OG1)")

    insts = []
    for i, p in enumerate(_array_of_tables(doc, "institutions", source)):
        f = _fields(p, _INSTITUTION, f"institutions[{i}]", source, unknown)
        for k in ("name", "role"):
            _no_comma(f[k], f"institutions[{i}].{k}", source)
        insts.append(Institution(**f))
    if not insts:
        raise InputError(f"{source}: lacks an [[institutions]] entry (the operating institution's name, role "
                         "and role_vocabulary are mandatory in OG1)")

    attrs = doc.get("attributes", {})
    if not isinstance(attrs, dict):
        raise InputError(f"{source}: attributes must be a table [attributes]")
    for k, v in attrs.items():
        if k in DERIVED_ATTRIBUTES:
            raise InputError(f"{source}: attributes.{k}: gins derives this global attribute; remove it")
        if isinstance(v, bool) or not isinstance(v, str | int | float):
            raise InputError(f"{source}: attributes.{k} must be a string or a number, not {_kind(v)}")

    for key in unknown:   # said once the file is otherwise valid, so that an error stays one line
        log.warning("%s: unknown key %s (ignored)", source, key)
    required = {"serial_number", "model", "wmo_identifier"}
    return Og1Meta(serial_number=serial, model=plat["model"], wmo_identifier=plat["wmo_identifier"],
                   deployment_time=t, deployment_latitude=lat, deployment_longitude=lon, data_mode=mode,
                   contributors=people, institutions=insts,
                   platform_optional={k: v for k, v in plat.items() if k not in required},
                   attributes=dict(attrs))
