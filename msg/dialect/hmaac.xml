<?xml version="1.0"?>
<!--
  HMAAC dialect: the messages of the Hierarchical Multi-Agent Actor-Critic search stack.

  It includes common.xml (the official MAVLink definitions, vendored beside this file), so one
  generated message set serves both the autopilot link and the link to the Coordination Point (CP).

  Message id block: 61000-61099 is reserved for this dialect (MAVLink leaves 60100 and up unallocated;
  ids stay unique across everything included). Ids in use:
    61000 HMAAC_OBSERVATION            UAV -> CP      observation upload
    61001 HMAAC_COORDINATION           CP  -> UAV     coordination action a_c
    61002 HMAAC_COORDINATION_GRADIENT  UAV -> CP      dQ_i/da_c for one step
    61003 HMAAC_PEER_ACTIONS           UAV <-> CP     actions exchanged for the MAAC baseline
    61004 HMAAC_EGO_GRID               sitl -> UAV    ego-centric grid sensor (depth-sensing stand-in)
    61005 HMAAC_STEP_RESULT            sitl -> UAV    reward terms, detections, collisions of one step
    61006 HMAAC_LINK_STATS             radio -> any   delivered/dropped counters per direction
    61007 HMAAC_TEAM_MAP               CP  -> UAV     a block of rows of the team's explored map
  61008-61099 are free for later messages of this dialect.

  Conventions: `step` is the decision step inside an episode (0 = first action of the episode), `episode`
  counts episodes from 0. `vehicle` is the 0-based vehicle index i; its MAVLink system id is i + 1.
  Every float must be finite; receivers reject NaN and infinity.

  Packed grids (observation and ego grid): a grid of `side` x `side` cells with `channels` binary
  channels is stored as bit planes. Cell (channel c, row r, column k) is bit number
  n = (c * side + r) * side + k, stored in byte n / 8 at bit n % 8 (least significant bit first).
  Row 0 is the row furthest ahead (north in the LOCAL_NED frame, forward in the body frame), column 0 the
  row's left end (west, or left); the vehicle's own cell is (side / 2, side / 2). Bits past
  side * side * channels are zero. With at most 64 bytes, side * side * channels <= 512.
-->
<mavlink>
  <include>common.xml</include>
  <dialect>61</dialect>
  <enums>
    <enum name="HMAAC_GRID_FRAME">
      <description>Orientation of an ego-centric grid.</description>
      <entry value="0" name="HMAAC_GRID_FRAME_LOCAL_NED">
        <description>Rows run north to south, columns west to east (grid aligned with the local NED frame).</description>
      </entry>
      <entry value="1" name="HMAAC_GRID_FRAME_BODY">
        <description>Rows run front to back, columns left to right (grid turned with the vehicle's heading).</description>
      </entry>
    </enum>
    <enum name="HMAAC_COLLISION" bitmask="true">
      <description>Kinds of collision a vehicle had during one decision step.</description>
      <entry value="1" name="HMAAC_COLLISION_UAV">
        <description>Another UAV came within the collision radius.</description>
      </entry>
      <entry value="2" name="HMAAC_COLLISION_OBSTACLE">
        <description>The vehicle entered a cell occupied by an obstacle or a building.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="61000" name="HMAAC_OBSERVATION">
      <description>Observation o_i of one UAV for one decision step, uploaded to the Coordination Point (UAV to CP). Layout version 2 (the default observation): scalars = [north position normalised to the area, -1..1 inside it; east position normalised likewise; cos(heading); sin(heading); velocity north and east (forward and right with a body-frame observation) divided by the speed of a unit action, -2..2; position inside the grid's centre cell along north and east, -1 at the south or west edge to +1 at the north or east edge, -2..2], grid = 7 x 7 cells x 3 channels {static obstacles, other vehicles sensed, cells explored in this UAV's own map}. Other layouts (for example the obstacle-only grid) change scalar_count, grid_side and grid_channels; the observation vector is scalars[0..scalar_count] followed by the grid bits as 0/1 in bit order.</description>
      <field type="uint32_t" name="step">Decision step inside the episode.</field>
      <field type="uint32_t" name="episode">Episode counter.</field>
      <field type="float[8]" name="scalars">Continuous observation terms, the first scalar_count used, the rest zero. Range -4..4 (normalised positions may leave 0..1 by the geofence margin).</field>
      <field type="uint8_t" name="target_system">System id of the Coordination Point.</field>
      <field type="uint8_t" name="target_component">Component id of the Coordination Point.</field>
      <field type="uint8_t" name="vehicle">0-based vehicle index i, range 0..199.</field>
      <field type="uint8_t" name="layout">Observation layout version, range 2..2 (2 = the layout described above; 1, without the velocity and in-cell terms, is no longer accepted).</field>
      <field type="uint8_t" name="scalar_count">Number of scalars used, range 0..8.</field>
      <field type="uint8_t" name="grid_side">Grid side length in cells, odd, range 1..21.</field>
      <field type="uint8_t" name="grid_channels">Number of grid channels (bit planes), range 1..8.</field>
      <field type="uint8_t[64]" name="grid">Packed grid bits (see the dialect header); trailing zero bytes are truncated on the wire.</field>
    </message>
    <message id="61001" name="HMAAC_COORDINATION">
      <description>Coordination action a_c = mu_h(o) for one UAV and one step (CP to UAV). A UAV that does not receive it keeps acting on the last one it received.</description>
      <field type="uint32_t" name="step">Decision step the action was computed for.</field>
      <field type="uint32_t" name="episode">Episode counter.</field>
      <field type="float[16]" name="action">Coordination action, the first count values used, the rest zero. Range -1..1 (tanh head).</field>
      <field type="uint8_t" name="target_system">System id of the UAV (vehicle index + 1).</field>
      <field type="uint8_t" name="target_component">Component id of the UAV's companion computer.</field>
      <field type="uint8_t" name="count">Dimension k of the coordination action, range 1..16.</field>
    </message>
    <message id="61002" name="HMAAC_COORDINATION_GRADIENT">
      <description>Gradient g_i = dQ_i(o_i, mu_i(o_i, a_c))/da_c of the UAV's local critic with respect to the coordination action it acted on at `step` (UAV to CP, equation 5). The CP applies it only while it still caches its forward pass for that step.</description>
      <field type="uint32_t" name="step">Decision step whose coordination action the gradient belongs to.</field>
      <field type="uint32_t" name="episode">Episode counter.</field>
      <field type="float[16]" name="gradient">dQ/da_c, the first count values used, the rest zero. Any finite value.</field>
      <field type="uint8_t" name="target_system">System id of the Coordination Point.</field>
      <field type="uint8_t" name="target_component">Component id of the Coordination Point.</field>
      <field type="uint8_t" name="vehicle">0-based vehicle index i, range 0..199.</field>
      <field type="uint8_t" name="count">Dimension k of the coordination action, range 1..16.</field>
    </message>
    <message id="61003" name="HMAAC_PEER_ACTIONS">
      <description>Low-level actions of a contiguous block of vehicles for one step, for the MAAC baseline whose critic needs every UAV's action. A UAV sends its own action (count = 1); the CP relays the team's actions in blocks of at most floor(56 / action_dim) vehicles.</description>
      <field type="uint32_t" name="step">Decision step the actions were taken at.</field>
      <field type="uint32_t" name="episode">Episode counter.</field>
      <field type="uint32_t" name="valid">Bit j set: the action of vehicle first_vehicle + j is known for this step; unknown entries are zero.</field>
      <field type="float[56]" name="actions">Actions, vehicle-major: entry j occupies actions[j * action_dim .. (j + 1) * action_dim]. Range -1..1 (normalised north velocity, east velocity, yaw rate).</field>
      <field type="uint8_t" name="target_system">Receiving system id (0 = every UAV).</field>
      <field type="uint8_t" name="target_component">Receiving component id (0 = all).</field>
      <field type="uint8_t" name="first_vehicle">Vehicle index of entry 0, range 0..199.</field>
      <field type="uint8_t" name="count">Number of vehicles in this block, range 1..32, with first_vehicle + count &lt;= 200 and count * action_dim &lt;= 56.</field>
      <field type="uint8_t" name="action_dim">Dimension of one action, range 1..8.</field>
    </message>
    <message id="61004" name="HMAAC_EGO_GRID">
      <description>Ego-centric grid sensed around one vehicle at a decision step (sitl to UAV): the stand-in for depth sensing. Channel 0 = static obstacles and buildings, channel 1 = other vehicles within sensing range. The UAV adds its own explored map to build its observation.</description>
      <field type="uint32_t" name="step">Decision step the grid was sensed at.</field>
      <field type="uint32_t" name="time_boot_ms" units="ms">Simulator time since boot.</field>
      <field type="int16_t" name="center_north">Area cell row (north index) of the vehicle, range -1000..1000 (outside 0..rows-1 when outside the area).</field>
      <field type="int16_t" name="center_east">Area cell column (east index) of the vehicle, range -1000..1000.</field>
      <field type="uint8_t" name="target_system">System id of the UAV.</field>
      <field type="uint8_t" name="target_component">Component id of the UAV's companion computer.</field>
      <field type="uint8_t" name="vehicle">0-based vehicle index i, range 0..199.</field>
      <field type="uint8_t" name="frame" enum="HMAAC_GRID_FRAME">Orientation of the grid.</field>
      <field type="uint8_t" name="side">Grid side length in cells, odd, range 1..21.</field>
      <field type="uint8_t" name="channels">Number of channels (bit planes), range 1..8.</field>
      <field type="uint8_t[64]" name="grid">Packed grid bits (see the dialect header).</field>
    </message>
    <message id="61005" name="HMAAC_STEP_RESULT">
      <description>Outcome of one vehicle's decision step (sitl to UAV): the stand-in for the detector and the collision check, with the reward terms of the paper (+1 per cell first explored by the team, +5 per victim first found, -100 per collision, weights from config).</description>
      <field type="uint32_t" name="step">Decision step that just ended.</field>
      <field type="uint32_t" name="episode">Episode counter.</field>
      <field type="float" name="reward">Total reward r_i of the step (the sum of the three terms below). Any finite value.</field>
      <field type="float" name="reward_explore">Exploration term. Any finite value.</field>
      <field type="float" name="reward_victim">Victim term. Any finite value.</field>
      <field type="float" name="reward_collision">Collision term (negative). Any finite value.</field>
      <field type="int16_t" name="cell_north">Area cell row under the camera footprint's centre, range -1000..1000.</field>
      <field type="int16_t" name="cell_east">Area cell column under the camera footprint's centre, range -1000..1000.</field>
      <field type="uint16_t" name="cells_new">Cells this vehicle explored first for the team during the step.</field>
      <field type="uint8_t" name="target_system">System id of the UAV.</field>
      <field type="uint8_t" name="target_component">Component id of the UAV's companion computer.</field>
      <field type="uint8_t" name="vehicle">0-based vehicle index i, range 0..199.</field>
      <field type="uint8_t" name="victims_detected">Detections reported by the detector in the footprint (false alarms included).</field>
      <field type="uint8_t" name="victims_new">True victims this vehicle found first for the team.</field>
      <field type="uint8_t" name="collisions_uav">UAV-UAV collisions during the step.</field>
      <field type="uint8_t" name="collisions_obstacle">UAV-obstacle collisions during the step.</field>
      <field type="uint8_t" name="collision_flags" enum="HMAAC_COLLISION" display="bitmask">Kinds of collision during the step.</field>
      <field type="uint8_t" name="done">1 if the episode ended with this step, else 0.</field>
    </message>
    <message id="61006" name="HMAAC_LINK_STATS">
      <description>Cumulative link-model counters for one vehicle's link to the CP (the radio to anyone who listens). Up = UAV to CP, down = CP to UAV. dropped counts every loss (random, burst and shadow); shadowed is the part lost to shadow zones.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time of the snapshot since boot.</field>
      <field type="uint32_t" name="up_sent">Messages offered to the uplink.</field>
      <field type="uint32_t" name="up_delivered">Uplink deliveries (duplicates included).</field>
      <field type="uint32_t" name="up_dropped">Uplink messages lost.</field>
      <field type="uint32_t" name="up_shadowed">Uplink messages lost to shadow zones.</field>
      <field type="uint32_t" name="up_duplicated">Extra uplink copies delivered.</field>
      <field type="uint32_t" name="down_sent">Messages offered to the downlink.</field>
      <field type="uint32_t" name="down_delivered">Downlink deliveries (duplicates included).</field>
      <field type="uint32_t" name="down_dropped">Downlink messages lost.</field>
      <field type="uint32_t" name="down_shadowed">Downlink messages lost to shadow zones.</field>
      <field type="uint32_t" name="down_duplicated">Extra downlink copies delivered.</field>
      <field type="float" name="up_latency_mean" units="ms">Mean one-way uplink latency of delivered messages, range 0..60000.</field>
      <field type="float" name="down_latency_mean" units="ms">Mean one-way downlink latency of delivered messages, range 0..60000.</field>
      <field type="uint8_t" name="target_system">Receiving system id (0 = anyone).</field>
      <field type="uint8_t" name="target_component">Receiving component id (0 = all).</field>
      <field type="uint8_t" name="vehicle">0-based vehicle index i, range 0..199.</field>
    </message>
    <message id="61007" name="HMAAC_TEAM_MAP">
      <description>A block of rows of the team's explored map as the CP knows it from the observations that reached it (CP to UAV, with [net] share_team_map). Area cell (row, col) of the block, row_start &lt;= row &lt; row_start + rows, is bit n = (row - row_start) * area_cols + col, stored in byte n / 8 at bit n % 8 (least significant bit first); 1 = explored. Rows are north indices (row 0 is the southernmost), columns east indices. A map goes out as ceil(area_rows / rows) blocks of at most 1792 cells; a UAV merges every block of its episode into the explored channel of its observation.</description>
      <field type="uint32_t" name="step">Decision step the map was sent at.</field>
      <field type="uint32_t" name="episode">Episode counter (the UAVs' episode of the observations it was built from).</field>
      <field type="uint16_t" name="area_rows">Rows of the whole area, range 1..1000.</field>
      <field type="uint16_t" name="area_cols">Columns of the whole area, range 1..1000.</field>
      <field type="uint16_t" name="row_start">First area row of this block, below area_rows.</field>
      <field type="uint8_t" name="target_system">System id of the UAV (0 = every UAV).</field>
      <field type="uint8_t" name="target_component">Component id of the UAV's companion computer (0 = all).</field>
      <field type="uint8_t" name="rows">Rows in this block, range 1..255, with row_start + rows &lt;= area_rows and rows * area_cols &lt;= 1792.</field>
      <field type="uint8_t[224]" name="cells">Packed explored bits of the block; bits past rows * area_cols are zero.</field>
    </message>
  </messages>
</mavlink>
