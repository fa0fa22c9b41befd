"""``gins export``: navigation solutions in community formats (OceanGliders OG1 netCDF)."""

from __future__ import annotations

import click

from gins.cli.common import emit, json_option, run_command


@click.group("export")
def export() -> None:
    """Export a mission's navigation solution to community formats: OceanGliders OG1 netCDF.

    \b
    Examples:
      gins export og1 out-sg167/ -o sg167-og1.nc --meta deployment.toml
    """


@export.command()
@click.argument("out", metavar="OUT", type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(), help="The OG1 netCDF-4 file to write.")
@click.option("--meta", "meta_path", required=True, type=click.Path(),
              help="TOML with the platform, deployment, PI and institution (see below).")
@click.option("--filter", "filter_name", metavar="NAME",
              help="The solution OUT/nav/NAME/ (default: dr when present, else the first found).")
@json_option
@run_command
def og1(out, output, meta_path, filter_name, as_json) -> None:
    """The mission in OUT (a gins pipeline or process output folder, or one of its nav/<filter>/
    folders) as an OceanGliders 1.0 trajectory: netCDF-4, CF-1.10, dimension N_MEASUREMENTS.

    Variables: TIME, LATITUDE, LONGITUDE, DEPTH, HEADING, PITCH, ROLL, the position uncertainty
    (POSITION_STD_NORTH/EAST [m], LATITUDE_STD/LONGITUDE_STD [deg]), the dead-reckoning flag
    POSITIONING_METHOD, the GPS fixes as rows of their own (TIME_GPS, LATITUDE_GPS,
    LONGITUDE_GPS), each dive's depth-averaged current (WCUR_X, WCUR_Y with their _STD),
    DIVE_NUMBER, PHASE, and the platform and deployment variables.

    \b
    --meta TOML (each missing mandatory key is refused by name):
      [platform]      serial_number, model, wmo_identifier ("" if none);
                      optional name, maker, depth_rating, model_vocabulary, ...
      [deployment]    time (with a time zone), latitude, longitude, data_mode (R P A D M)
      [[contributors]] name, email, role, role_vocabulary (one with role = "PI")
      [[institutions]] name, role, role_vocabulary (the operator)
      [attributes]    further global attributes (project, naming_authority, comment, ...)

    \b
    Examples:
      gins export og1 out-sg167 -o sg167.nc --meta sg167-meta.toml
      gins export og1 out -o glider.nc --meta meta.toml --filter ekf-rk4
    """
    from gins.export.og1 import build
    from gins.io.og1 import find_solution, read_meta, read_solution, write

    meta = read_meta(meta_path)
    folder, name = find_solution(out, filter_name)
    nav, dives, fixes, info = read_solution(folder)
    ds = build(nav, dives, fixes, meta, nav_info=info, filter_name=name)
    write(ds, output, inputs=[out, meta_path])
    n = ds.sizes["N_MEASUREMENTS"]
    emit({"output": str(output), "id": meta.id, "rows": int(n), "epochs": len(nav), "filter": name,
          "fixes": len(fixes), "dives": len(dives)},
         f"{output}: OG1 trajectory {meta.id}, {n} rows ({len(nav)} epochs of filter {name}, "
         f"{len(fixes)} GPS fixes), {len(dives)} dive(s)", as_json)
