"""``gins import``: vendors' glider logs into gins streams (MCAP or Parquet)."""

from __future__ import annotations

import logging

import click

from gins.cli.common import emit, json_option, log_summary, parse_topics, run_command, topic_option
from gins.io import write_log

log = logging.getLogger(__name__)


@click.group("import")
def import_group() -> None:
    """Import vendors' logs (Seaglider, Slocum, PX4 ULog, ROS bags) as gins logs.

    A log is imported when gins can navigate with it: an IMU, or an attitude with depth.

    \b
    Examples:
      gins import seaglider dives/ -o sg167/
      gins import ulog flight.ulg -o flight.mcap
      gins import rosbag test1.bag -o husky.mcap --imu-mount 90,0,-90 --orientation-frame nwu
    """


@import_group.command()
@click.argument("files", metavar="FILE.nc|FOLDER...", nargs=-1, required=True, type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(), help="Output .mcap file or Parquet folder.")
@click.option("--speed-source", type=click.Choice(["hdm", "gsm", "model"]), default="hdm", show_default=True,
              help="Speed through the water: the basestation's hydrodynamic model (speed, glide_angle), its "
              "glide-slope model (speed_gsm, glide_angle_gsm), or none (model: gins's flight model runs in the "
              "navigator from the depth rate, the pitch and the recorded hd_a/hd_b/hd_c).")
@json_option
@run_command
def seaglider(files, output, speed_source, as_json) -> None:
    """Seaglider basestation netCDF dives (files, or folders of p*.nc) into streams: mag (raw counts,
    FLU), ahrs (eng_head made true, eng_pitchAng, eng_rollAng), depth, gps (the dive's fixes), speed
    (the basestation's flight model, with its glide angle) and dr (the basestation's dead reckoning);
    the flight constants, the dive number and the basestation's depth-averaged current in the
    metadata. Several dives are concatenated in time order.

    \b
    Examples:
      gins import seaglider p1670096.nc -o sg96.mcap
      gins import seaglider mission/ -o mission/ --speed-source gsm
    """
    from gins.io.importers.seaglider import dive_files, read_dives

    paths = dive_files(files)
    lg = read_dives(paths, speed_source)
    write_log(lg, output, inputs=paths)
    n = sum(len(df) for df in lg.streams.values())
    emit(log_summary(output, lg, inputs=[str(p) for p in paths], speed_source=speed_source),
         f"{output}: {len(paths)} dive(s), speed {speed_source}, streams {', '.join(sorted(lg.streams))}, "
         f"{n} samples", as_json)


@import_group.command()
@click.argument("files", metavar="FILE...", nargs=-1, required=True, type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(), help="Output .mcap file or Parquet folder.")
@click.option("--cache", type=click.Path(),
              help="Folder of the .cac sensor-list cache (default: cac/ beside the files).")
@json_option
@run_command
def slocum(files, output, cache, as_json) -> None:
    """Teledyne Slocum .dbd/.ebd files (through dbdreader) into streams: ahrs (m_heading, magnetic,
    m_pitch, m_roll), depth, gps (surface fixes), dr (the glider's own dead reckoning), water_velocity
    and water_velocity_final (m_water_vx/vy, m_final_water_vx/vy) and ctd (the science record time
    with the CTD's own clock as t_instrument, a second clock for gins align); the glider's DAC for
    the segment, its angle of attack and declination in the metadata.

    \b
    Examples:
      gins import slocum amadeus-2014-204-05-000.dbd amadeus-2014-204-05-000.ebd -o amadeus.mcap
      gins import slocum data/*.dbd -o segments/ --cache data/cac
    """
    from gins.io.importers.slocum import read_files

    lg = read_files(files, cache)
    write_log(lg, output, inputs=list(files))
    n = sum(len(df) for df in lg.streams.values())
    emit(log_summary(output, lg, inputs=list(files)),
         f"{output}: {len(files)} file(s), streams {', '.join(sorted(lg.streams))}, {n} samples", as_json)


@import_group.command()
@click.argument("file", metavar="FILE.ulg", type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(), help="Output .mcap file or Parquet folder.")
@click.option("--instance", type=click.IntRange(0, 255), default=None,
              help="Instance of multi-instance topics (sensor_mag, sensor_gyro, ...; default: the first).")
@click.option("--raw-imu", is_flag=True,
              help="The IMU from sensor_gyro + sensor_accel (raw, one instance) instead of sensor_combined.")
@json_option
@run_command
def ulog(file, output, instance, raw_imu, as_json) -> None:
    """PX4 ULog flight log (through pyulog) into streams, FRD/NED made FLU/ENU: imu (sensor_combined),
    mag (vehicle_magnetometer, gauss -> T), ahrs (vehicle_attitude, the autopilot's estimate), gps
    (vehicle_gps_position, eph/epv as std), baro (barometric altitude) and speed (true airspeed). The
    declination the autopilot applied (its field model's with EKF2_DECL_TYPE bit 0 and a GPS fix, else
    EKF2_MAG_DECL or ATT_MAG_DECL) is the log's declination_deg; the attitude's heading is true in the
    first case and made magnetic in the second, so that reports compare it like for like. Times are UTC
    when the GPS gives it. A log needs an IMU (or an attitude with depth) to be imported.

    \b
    Examples:
      gins import ulog flight.ulg -o flight.mcap
      gins import ulog flight.ulg -o flight/ --raw-imu --instance 1
    """
    from gins.io.importers.ulog import read_ulog

    lg = read_ulog(file, instance=instance, raw_imu=raw_imu)
    write_log(lg, output, inputs=[file])
    n = sum(len(df) for df in lg.streams.values())
    emit(log_summary(output, lg, input=str(file), declination_deg=float(lg.meta["declination_deg"]),
                     declination_source=lg.meta["declination_source"], time_base=lg.meta["time_base"]),
         f"{output}: streams {', '.join(sorted(lg.streams))}, {n} samples; declination "
         f"{float(lg.meta['declination_deg']):g} deg ({lg.meta['declination_source']}), attitude heading "
         f"{lg.stream_meta.get('ahrs', {}).get('heading_reference', '-')}, "
         f"time base {lg.meta['time_base'].split(' ')[0]}", as_json)


@import_group.command()
@click.argument("bag", metavar="FILE.bag|DIR", type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(), help="Output .mcap file or Parquet folder.")
@click.option("--imu-mount", metavar="PRESET|R,P,Y",
              help="The IMU's mount in base_link: flu, frd, rfu, or roll,pitch,yaw [deg] as a static transform "
                   "base_link -> imu (default: /tf_static in the bag, else flu).")
@click.option("--orientation-frame", type=click.Choice(["enu", "nwu", "ned"]), default="enu", show_default=True,
              help="World frame of the IMU's orientation (REP-103: enu; some drivers: nwu or ned).")
@click.option("--heading-reference", type=click.Choice(["magnetic", "true"]), default="magnetic",
              show_default=True, help="North of the IMU orientation's heading.")
@json_option
@topic_option
@run_command
def rosbag(bag, output, imu_mount, orientation_frame, heading_reference, as_json, topics) -> None:
    """ROS 1 bag or ROS 2 bag folder (through rosbags, no ROS needed) into streams, topics chosen by type:
    imu and ahrs (sensor_msgs/Imu, its orientation when filled), mag (MagneticField), gps (NavSatFix,
    covariance as std), speed (Odometry or TwistStamped), depth (FluidPressure). --topic STREAM=TOPIC
    picks a topic; the IMU's mount comes from --imu-mount or /tf_static and is checked against gravity.

    \b
    Examples:
      gins import rosbag run.bag -o run.mcap
      gins import rosbag test1.bag -o husky.mcap --imu-mount 90,0,-90
      gins import rosbag rosbag2_dir/ -o run/ --topic imu=/imu/data_raw --topic ahrs=/imu/data
    """
    from gins.io.importers.rosbag import read_bag

    lg = read_bag(bag, parse_topics(topics), imu_mount, orientation_frame, heading_reference)
    write_log(lg, output, inputs=[bag])
    n = sum(len(df) for df in lg.streams.values())
    mount = lg.stream_meta.get("imu", lg.stream_meta.get("ahrs", {})).get("mount_source")
    emit(log_summary(output, lg, input=str(bag), imu_mount=mount),
         f"{output}: streams {', '.join(sorted(lg.streams))}, {n} samples" + (f"; IMU mount: {mount}" if mount else ""),
         as_json)
