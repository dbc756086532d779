<?xml version="1.0"?>
<!--
  uavf: MAVLink 2 dialect of the ground link (paper Sec. IV-F; issue 6).
  Only what standard messages do not carry.  Message ids 43000-43008 are free in
  common.xml, ardupilotmega.xml and every dialect shipped with pymavlink 2.4.50
  (icarous uses 42000-42001, cubepilot 50001-50005, csAirLink 52000-52001).
  MAV_CMD extensions 43100-43102 are free too (common/ardupilot use 43000-43005).
  Frame: local ENU (x east, y north, z up), metres, seconds, as everywhere inside
  the project; NED appears only in the autopilot adapter.
  The include is the subset of pymavlink's common.xml the link uses (cut by
  onboard/dialect/generate.py: STANDARD_MESSAGES, their enums, a few MAV_CMD).
  Regenerate the Python module with:  python -m onboard.dialect.generate
-->
<mavlink>
  <include>uavf_common.xml</include>
  <version>1</version>
  <dialect>0</dialect>
  <enums>
    <enum name="UAVF_MAP_KIND">
      <description>What a map transfer carries.</description>
      <entry value="0" name="UAVF_MAP_KIND_FULL">
        <description>A whole map (onboard.groundlink.mapcodec full encoding).</description>
      </entry>
      <entry value="1" name="UAVF_MAP_KIND_DELTA">
        <description>A delta against base_version (mapcodec delta encoding); map_crc32 is of the resulting whole map.</description>
      </entry>
      <entry value="2" name="UAVF_MAP_KIND_FULL_ZLIB">
        <description>A whole map, its encoding zlib-compressed (RFC 1950); blob_size/blob_crc32 are of the compressed bytes.</description>
      </entry>
      <entry value="3" name="UAVF_MAP_KIND_DELTA_ZLIB">
        <description>A delta, zlib-compressed (RFC 1950); blob_size/blob_crc32 are of the compressed bytes.</description>
      </entry>
    </enum>
    <enum name="UAVF_MAP_ACK_STATUS">
      <description>State of a map transfer at the receiver.</description>
      <entry value="0" name="UAVF_MAP_ACK_IN_PROGRESS">
        <description>Fragments still missing; the bitmap says which arrived.</description>
      </entry>
      <entry value="1" name="UAVF_MAP_ACK_APPLIED">
        <description>Complete, verified and applied: this version is now the current map.</description>
      </entry>
      <entry value="2" name="UAVF_MAP_ACK_BAD_CHECKSUM">
        <description>All fragments arrived but a checksum did not match; the old map is kept.</description>
      </entry>
      <entry value="3" name="UAVF_MAP_ACK_STALE_VERSION">
        <description>The version is not newer than the current map; ignored.</description>
      </entry>
      <entry value="4" name="UAVF_MAP_ACK_UNKNOWN_BASE">
        <description>A delta whose base_version is not the current map; send a full map.</description>
      </entry>
      <entry value="5" name="UAVF_MAP_ACK_INVALID_CONTENT">
        <description>The map did not decode or failed validation (e.g. an edge to a missing vertex); the old map is kept.</description>
      </entry>
      <entry value="6" name="UAVF_MAP_ACK_TOO_LARGE">
        <description>The announced size exceeds what the receiver accepts.</description>
      </entry>
    </enum>
    <enum name="UAVF_FLIGHT_MODE">
      <description>Dual-mode logic of the paper (Sec. III): safe mode (formation keeping) or danger mode (avoidance).</description>
      <entry value="0" name="UAVF_FLIGHT_MODE_AUTO">
        <description>Let the onboard mode logic choose.</description>
      </entry>
      <entry value="1" name="UAVF_FLIGHT_MODE_SAFE">
        <description>Force safe mode (formation keeping).</description>
      </entry>
      <entry value="2" name="UAVF_FLIGHT_MODE_DANGER">
        <description>Force danger mode (independent avoidance).</description>
      </entry>
      <entry value="3" name="UAVF_FLIGHT_MODE_HOLD">
        <description>Hold position / loiter.</description>
      </entry>
      <entry value="4" name="UAVF_FLIGHT_MODE_RTL">
        <description>Reported only: the UAV left the formation for its autopilot's return to launch (MAV_CMD_NAV_RETURN_TO_LAUNCH); AUTO or SAFE resumes.</description>
      </entry>
      <entry value="5" name="UAVF_FLIGHT_MODE_LAND">
        <description>Reported only: the UAV left the formation for its autopilot's landing (MAV_CMD_NAV_LAND).</description>
      </entry>
      <entry value="6" name="UAVF_FLIGHT_MODE_SINGLE_FILE">
        <description>Reported only: danger mode, in single file through a narrow passage (Sec. IV-C-1).</description>
      </entry>
      <entry value="7" name="UAVF_FLIGHT_MODE_LOITER">
        <description>Reported only: danger mode, no path to the goal: holding on a loiter circle (or retracing its track).</description>
      </entry>
    </enum>
    <enum name="MAV_CMD">
      <entry value="43100" name="MAV_CMD_UAVF_SET_FLIGHT_MODE" hasLocation="false" isDestination="false">
        <description>Operator command: set the formation flight mode.</description>
        <param index="1" label="Mode" enum="UAVF_FLIGHT_MODE">Flight mode.</param>
        <param index="2">Empty.</param>
        <param index="3">Empty.</param>
        <param index="4">Empty.</param>
        <param index="5">Empty.</param>
        <param index="6">Empty.</param>
        <param index="7">Empty.</param>
      </entry>
      <entry value="43101" name="MAV_CMD_UAVF_SET_GOAL" hasLocation="false" isDestination="true">
        <description>Operator command: set the formation goal point (local ENU).</description>
        <param index="1" label="East" units="m">Goal x, east.</param>
        <param index="2" label="North" units="m">Goal y, north.</param>
        <param index="3" label="Up" units="m">Goal z, up.</param>
        <param index="4">Empty.</param>
        <param index="5">Empty.</param>
        <param index="6">Empty.</param>
        <param index="7">Empty.</param>
      </entry>
      <entry value="43102" name="MAV_CMD_UAVF_SET_FORMATION" hasLocation="false" isDestination="false">
        <description>Operator command: select a formation shape and its spacing.</description>
        <param index="1" label="Shape" minValue="0" increment="1">Formation shape index (scenario-defined).</param>
        <param index="2" label="Spacing" units="m" minValue="0">Nominal spacing between neighbours.</param>
        <param index="3">Empty.</param>
        <param index="4">Empty.</param>
        <param index="5">Empty.</param>
        <param index="6">Empty.</param>
        <param index="7">Empty.</param>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="43000" name="UAVF_MAP_ANNOUNCE">
      <description>Ground to UAV: a map version is about to be (or is being) transferred.  Re-sent by the sender to ask for a UAVF_MAP_ACK.</description>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="uint32_t" name="version">Map version being transferred (strictly increasing).</field>
      <field type="uint32_t" name="base_version">Version the delta applies to (0 for a full map).</field>
      <field type="uint8_t" name="kind" enum="UAVF_MAP_KIND">Full map or delta.</field>
      <field type="uint32_t" name="blob_size" units="bytes">Size of the transferred blob.</field>
      <field type="uint32_t" name="blob_crc32">CRC-32 (zlib) of the transferred blob.</field>
      <field type="uint32_t" name="map_crc32">CRC-32 (zlib) of the canonical encoding of the whole resulting map.</field>
      <field type="uint16_t" name="fragment_count">Number of UAVF_MAP_FRAGMENT messages (blob_size / 240, rounded up).</field>
      <field type="uint16_t" name="obstacle_count">Buffered obstacle polygons in the resulting map.</field>
      <field type="uint16_t" name="vertex_count">Visibility-graph vertices in the resulting map.</field>
    </message>
    <message id="43001" name="UAVF_MAP_FRAGMENT">
      <description>Ground to UAV: one 240-byte slice of a map blob.</description>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="uint32_t" name="version">Map version this fragment belongs to.</field>
      <field type="uint16_t" name="index">Fragment index, 0 .. fragment_count - 1; bytes [240 index, 240 index + len) of the blob.</field>
      <field type="uint8_t" name="len" units="bytes">Valid bytes in data (240 except in the last fragment).</field>
      <field type="uint8_t[240]" name="data">Blob bytes.</field>
    </message>
    <message id="43002" name="UAVF_MAP_ACK">
      <description>UAV to ground: state of a map transfer (selective acknowledgement).</description>
      <field type="uint32_t" name="version">Map version acknowledged.</field>
      <field type="uint8_t" name="status" enum="UAVF_MAP_ACK_STATUS">Transfer state.</field>
      <field type="uint32_t" name="current_version">Version of the map the UAV flies on now.</field>
      <field type="uint16_t" name="received_count">Fragments received so far.</field>
      <field type="uint16_t" name="bitmap_offset">Fragment index of bit 0 of bitmap (a multiple of 8).</field>
      <field type="uint8_t[32]" name="bitmap">Bit i (LSB first in byte i/8) set: fragment bitmap_offset + i received.</field>
    </message>
    <message id="43003" name="UAVF_GAINS">
      <description>Ground to UAV: safe-mode formation gains (paper Sec. III, LQR reference generator) as a row-major K matrix then the feedforward vector.  Idempotent; re-sent until UAVF_LINK_STATUS reports gains_version.</description>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="uint32_t" name="version">Gains version (strictly increasing).</field>
      <field type="uint16_t" name="offset">Index of values[0] in the flattened gain vector [K (k_rows x k_cols, row-major), feedforward (ff_len)].</field>
      <field type="uint8_t" name="k_rows">Rows of K.</field>
      <field type="uint8_t" name="k_cols">Columns of K.</field>
      <field type="uint8_t" name="ff_len">Length of the feedforward vector.</field>
      <field type="uint8_t" name="count">Valid entries in values.</field>
      <field type="float[56]" name="values">Gain entries (SI units of the controller).</field>
    </message>
    <message id="43004" name="UAVF_OBSTACLE_REPORT">
      <description>UAV to ground: an obstacle detected on board, as a convex polygon in local ENU.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="uint16_t" name="report_id">Sequence number of the report at this UAV (repeats refer to the same obstacle).</field>
      <field type="uint8_t" name="vertex_count">Valid vertices (3..8).</field>
      <field type="float[8]" name="x_m" units="m">Vertex x, east.</field>
      <field type="float[8]" name="y_m" units="m">Vertex y, north.</field>
    </message>
    <message id="43005" name="UAVF_STATE_ENU">
      <description>A UAV's state in local ENU: UAV to ground for its own state, ground to UAV to relay a neighbour's (source_system says whose; the sender's header sysid stays the relay's).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp of the state at its source UAV.</field>
      <field type="uint8_t" name="source_system">System ID of the UAV whose state this is.</field>
      <field type="float" name="x_m" units="m">Position x, east.</field>
      <field type="float" name="y_m" units="m">Position y, north.</field>
      <field type="float" name="z_m" units="m">Position z, up.</field>
      <field type="float" name="vx_m_s" units="m/s">Velocity x, east.</field>
      <field type="float" name="vy_m_s" units="m/s">Velocity y, north.</field>
      <field type="float" name="vz_m_s" units="m/s">Velocity z, up.</field>
      <extensions/>
      <field type="float" name="ax_m_s2" units="m/s/s">Acceleration x, east, commanded from this time on (0: none or unknown); receivers predict the state with it.</field>
      <field type="float" name="ay_m_s2" units="m/s/s">Acceleration y, north, commanded from this time on.</field>
      <field type="float" name="az_m_s2" units="m/s/s">Acceleration z, up, commanded from this time on.</field>
    </message>
    <message id="43006" name="UAVF_LINK_STATUS">
      <description>UAV to ground, 1 Hz: what the UAV flies on and what its ground link rejected.</description>
      <field type="uint32_t" name="map_version">Current (applied) map version.</field>
      <field type="uint32_t" name="gains_version">Current (applied) gains version.</field>
      <field type="uint16_t" name="bad_crc">Frames rejected by CRC (wraps).</field>
      <field type="uint16_t" name="bad_signature">Frames rejected: unsigned, wrong signature, or replayed (wraps).</field>
      <field type="uint16_t" name="maps_rejected">Map transfers rejected (checksum, content, stale) (wraps).</field>
      <field type="uint8_t" name="flight_mode" enum="UAVF_FLIGHT_MODE">Mode the UAV is in.</field>
      <extensions/>
      <field type="uint8_t" name="autopilot_armed">What the UAV's autopilot reports: 2 armed, 1 disarmed, 0 unknown (no autopilot state yet, or a sender without this field).</field>
      <field type="char[16]" name="autopilot_mode">The autopilot's mode name as the UAV's backend reads it (e.g. offboard, GUIDED, LOITER; empty: unknown).</field>
    </message>
    <message id="43007" name="UAVF_STATE_BATCH">
      <description>Ground to UAV: several relayed UAVF_STATE_ENU in one frame (one header and one signature instead of one each). Entries are packed little-endian, 41 bytes each: time_boot_ms uint32, source_system uint8, then x, y, z, vx, vy, vz, ax, ay, az as float32 (the UAVF_STATE_ENU fields, in its order and units). The receiver's link layer hands each entry on as a UAVF_STATE_ENU with this frame's header.</description>
      <field type="uint8_t" name="count">Entries in this batch (at most 6).</field>
      <field type="uint8_t[246]" name="entries">count packed entries; the rest zero (truncated on the wire).</field>
    </message>
    <message id="43008" name="UAVF_STATE_PACK">
      <description>Ground to UAV: relayed neighbour states, quantised, up to 15 (2-D) or 11 (3-D) to a frame. Each entry is packed little-endian: source_system uint8, time offset int16 (ms, added to time_boot_ms), then int16 position x, y[, z] (cm, added to origin_*_cm), velocity vx, vy[, vz] (cm/s) and commanded acceleration ax, ay[, az] (cm/s/s): 15 bytes in 2-D, 21 bytes when flags bit 0 (3-D) is set. Rounding to the centimetre grid bounds the quantisation error by 0.5 cm, 0.5 cm/s and 0.5 cm/s/s per axis. The receiver's link layer hands each entry on as a UAVF_STATE_ENU with this frame's header.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Reference time; each entry's time is this plus its offset.</field>
      <field type="int32_t" name="origin_x_cm" units="cm">Fleet origin x, east, of this frame.</field>
      <field type="int32_t" name="origin_y_cm" units="cm">Fleet origin y, north, of this frame.</field>
      <field type="int32_t" name="origin_z_cm" units="cm">Fleet origin z, up, of this frame (0 in 2-D).</field>
      <field type="uint8_t" name="count">Entries in this frame.</field>
      <field type="uint8_t" name="flags">Bit 0: 3-D entries (with z, vz, az); other bits 0.</field>
      <field type="uint8_t[237]" name="entries">count packed entries; the rest zero (truncated on the wire).</field>
    </message>
    <message id="43009" name="UAVF_PLAN">
      <description>UAV to ground, when its danger-mode plan changes (at most every 2 s; count 0 once when it has none any more): the path it flies, for the operator's map. Horizontal waypoints in local ENU, the UAV's position first.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time the plan was made (mission time at the UAV).</field>
      <field type="uint32_t" name="map_version">Map version the plan was made on (a UAV's own detections add 100000).</field>
      <field type="uint8_t" name="count">Valid waypoints (0: no plan; at most 16, a longer plan is cut after its 16th).</field>
      <field type="float[16]" name="x_m" units="m">Waypoint x, east.</field>
      <field type="float[16]" name="y_m" units="m">Waypoint y, north.</field>
    </message>
  </messages>
</mavlink>
