-- wsn_timekeeper.lua: the plan's trajectory, on the plan's clock, for the wsn-mission exporter
-- (ArduPilot Lua 5.3, Copter in AUTO).
--
-- The mission (mission.export.items) is: NAV_SCRIPT_TIME (command 1, timeouts adding up to the
-- mission period plus a slack, each at most 255 s), the take-off, then the plan's path as
-- ordinary waypoints, holds and the landing, each timed by a mark before it: a
-- MAV_CMD_DO_SEND_SCRIPT_MESSAGE with param1 = 0 (sensor wake-ups use ids from 1), param2 = the
-- planned arrival and param3 = the planned departure (s of mission time; they differ at a hold).
--
-- While the mission runs a NAV_SCRIPT_TIME, the vehicle is this script's: every 50 ms it sets a
-- position, velocity and acceleration target (vehicle:set_target_posvelaccel_NED) on the planned
-- path at mission time t, and ArduCopter's position controller flies it. The path is a C1 cubic
-- in time through every timed point at its planned time: at rest at a hold, at a repeated point
-- and at both ends, elsewhere the slope of the chord through its two neighbours; so the target
-- keeps the plan's time exactly and its velocity never jumps at a point. At a hold it stands
-- still until the planned departure: every UAV leaves its POP at the POP's time, and nothing
-- carries over from one POP to the next. At the end (the landing point reached after its planned
-- time) the script moves the mission on to NAV_LAND (mission:set_current_cmd), which ends the
-- NAV_SCRIPT_TIME. mission.export.target.target_track is the same law in Python.
--
-- Mission time 0 is the moment the vehicle is first seen in AUTO with the mission running (the
-- ground station's MISSION_START after a GUIDED take-off); it runs on through any pause.
--
-- Why position targets, not speeds: ArduCopter plans each waypoint leg's S-curve when the leg
-- starts and does not always follow a later speed change (a short leg has no room for it), so a
-- speed law steering waypoint legs stays a second or two off the plan around every corner and
-- stop. A target that moves on the plan's clock is followed within the position controller's
-- lag (about a metre at cruise), and its timing is the plan's by construction.
--
-- When the vehicle cannot keep up (the target runs ahead faster than WPNAV_SPEED, a head wind
-- beyond the airframe's reach) the position controller chases it at its limits and catches up
-- where the plan slows or holds; the script reports the distance behind the target (WTK_LAG, m,
-- 1 Hz NAMED_VALUE_FLOAT; STATUSTEXT once it passes WTK_WARN_M, every 10 s at most) and a
-- DataFlash WTK record (T mission time s, Lag m, Idx leg end) at 2 Hz. Without this script the
-- NAV_SCRIPT_TIME hovers until its timeout, and the mission then flies the waypoints untimed.
--
-- Parameters (declared here, so they exist once the script has run after a boot with SCR_ENABLE 1):
--   WTK_ENABLE    1    0: leave the NAV_SCRIPT_TIME at once (the waypoints fly untimed)
--   WTK_ARRIVE_M  2    distance (m) from the landing point at which the landing starts
--   WTK_WARN_M    5    distance (m) behind the target that is reported as STATUSTEXT

local PERIOD_MS = 50
local PARAM_TABLE_KEY = 74     -- unique among the vehicle's scripts (wsn_wakeup.lua has 73)
local PARAM_PREFIX = 'WTK_'
local PARAMS = {               -- order is the table index: never reorder, only append
  {'ENABLE', 1},
  {'ARRIVE_M', 2},
  {'WARN_M', 5},
}
local DEFAULTS = {}
for _, p in ipairs(PARAMS) do DEFAULTS[p[1]] = p[2] end

local CMD_SCRIPT_MESSAGE = 217
local CMD_SCRIPT_TIME = 42702
local CMD_LAND = 21
local MARK_ID = 0
local TRACK_CMD = 1            -- NAV_SCRIPT_TIME's command number for this script
local NAV_LAST = 95            -- MAV_CMD ids below this are navigation commands
local MODE_AUTO = 3
local SEV_ERROR, SEV_WARNING, SEV_INFO = 3, 4, 6
local REPORT_MS = 1000
local LOG_MS = 500
local WARN_REPEAT_MS = 10000

-- The timed nav items after the NAV_SCRIPT_TIME, in mission order, as flat arrays (a table per
-- point took four times the heap: with both scripts, a few hundred points passed SCR_HEAP_SIZE):
-- idx, cmd, n, e (m from the EKF origin), arr, dep (s), vn, ve (m/s); count.
local function new_points()
  return {count = 0, idx = {}, cmd = {}, n = {}, e = {}, arr = {}, dep = {}, vn = {}, ve = {}}
end
local legs = new_points()
local READ_CHUNK = 12  -- mission items read per run
local REREAD_MS = 3000
local reading = nil    -- the read under way: {next, count, i, cmd, p2, p3, x, y}
local snapshot = nil   -- the last whole read of the mission
local BUILD_CHUNK = 20 -- entries of a reading turned into timed points per run
local building = nil   -- the timed points being built from a reading
local prepared = nil   -- {from (the reading), legs}: the last whole build
local cursor = 2       -- the leg target_at found last (time only moves on)
local t0_ms = nil      -- millis() at mission time 0
local track_id = nil   -- the NAV_SCRIPT_TIME being flown (vehicle:nav_script_time's id)
local alt_d = 0.0      -- the target's down coordinate (m from the EKF origin): held as at the start
local landing = false
local start_delay_s = 0.0  -- mission time at which the tracking began
-- The start delay is won back over this long (s of mission time).
local CATCH_UP_S = 6.0
local running = false  -- AUTO with the mission running, at the last step
local last_report_ms, last_log_ms, last_warn_ms = nil, nil, nil
local last_error, last_error_ms = nil, nil

local function now_ms()
  return millis():toint()
end

local function get(name)
  local v = param:get(PARAM_PREFIX .. name)
  if v == nil then return DEFAULTS[name] end
  return v
end

local function report_error(text)
  local t = now_ms()
  text = string.gsub(tostring(text), '^[^:]*:%d+: ', '')
  if text ~= last_error or last_error_ms == nil or t - last_error_ms >= WARN_REPEAT_MS then
    gcs:send_text(SEV_ERROR, string.sub('WTK error: ' .. text, 1, 50))
    last_error, last_error_ms = text, t
  end
end

local function declare_params()
  if not param:add_table(PARAM_TABLE_KEY, PARAM_PREFIX, #PARAMS) then
    return false
  end
  for i, p in ipairs(PARAMS) do
    if not param:add_param(PARAM_TABLE_KEY, i, p[1], p[2]) then
      return false
    end
  end
  return true
end

local function set_tangent(L, k)
  -- The velocity the target has at timed point k (its neighbours read): zero at a hold and at
  -- both ends (the vehicle is at rest there), else the slope of the chord through its
  -- neighbours. With them the path is a C1 cubic in time through every point at its time: no
  -- velocity steps for the position controller to lag behind, and an acceleration to feed it
  -- forward. Set point by point as the build goes (one pass over a few hundred points at the
  -- end passed the instruction budget of a run).
  local function apart(a, b)
    -- more than 5 cm (a repeated point comes back within millimetres of 1e-7 degrees; a slow
    -- creep of the plan, tenths of a metre a slot, is motion and keeps its chord)
    local dn, de = L.n[b] - L.n[a], L.e[b] - L.e[a]
    return dn * dn + de * de > 0.0025
  end
  L.vn[k], L.ve[k] = 0.0, 0.0
  -- (A point repeated, such as the last waypoint and the landing over it, is a stop too.)
  if k > 1 and k < L.count and L.dep[k] <= L.arr[k] + 0.05 and apart(k - 1, k) and apart(k, k + 1) then
    local dt = L.arr[k + 1] - L.dep[k - 1]
    if dt > 0.05 then
      L.vn[k], L.ve[k] = (L.n[k + 1] - L.n[k - 1]) / dt, (L.e[k + 1] - L.e[k - 1]) / dt
    end
  end
end

local function read_some(ms)
  -- Read READ_CHUNK more mission items into the pass under way; a finished pass becomes the
  -- snapshot the tracking starts from. A whole mission in one run could pass the instruction
  -- budget of a run (SCR_VM_I_COUNT, 10 000 by default); a pass starts again REREAD_MS after the
  -- last (a mission sent since is read before any start a ground station can make that soon
  -- after an upload), at once when the item count changes. Kept as flat arrays: the scripting
  -- heap is small.
  local n = mission:num_commands()
  if reading == nil then
    if snapshot ~= nil and snapshot.count == n and ms - snapshot.done_ms < REREAD_MS then return end
    reading = {next = 1, count = n, i = {}, cmd = {}, p2 = {}, p3 = {}, x = {}, y = {}, sum = 0.0, wsum = 0.0}
  elseif reading.count ~= n then
    reading = nil
    return
  end
  local r = reading
  local last = math.min(n - 1, r.next + READ_CHUNK - 1)
  for i = r.next, last do
    local item = mission:get_item(i)
    if item ~= nil then
      local cmd = item:command()
      if cmd == CMD_SCRIPT_TIME or cmd < NAV_LAST or (cmd == CMD_SCRIPT_MESSAGE and math.floor(item:param1() + 0.5) == MARK_ID) then
        local k = #r.i + 1
        r.i[k], r.cmd[k], r.p2[k], r.p3[k], r.x[k], r.y[k] = i, cmd, item:param2(), item:param3(), item:x(), item:y()
        local v = cmd + r.p2[k] * 3.0 + r.p3[k] * 7.0 + r.x[k] * 1e-5 + r.y[k] * 3e-5
        r.sum, r.wsum = r.sum + v, r.wsum + v * k
      end
    end
  end
  r.next = last + 1
  if r.next > n - 1 then
    local s = snapshot
    if s ~= nil and s.count == r.count and #s.i == #r.i and s.sum == r.sum and s.wsum == r.wsum then
      -- The same mission again: keep the snapshot (and the timed points built from it), so
      -- an idle vehicle does not rebuild them every REREAD_MS and the heap stays small.
      s.done_ms, reading = ms, nil
    else
      r.done_ms = ms
      snapshot, reading = r, nil
    end
  end
end

local function build_some(origin)
  -- Turn BUILD_CHUNK more entries of the last reading into timed points (the timed nav items
  -- after the first NAV_SCRIPT_TIME: {idx, cmd, n, e (m from the EKF origin, on ArduPilot's own
  -- flat-earth scaling), arr, dep}), so that no run passes the instruction budget; true once
  -- `prepared` holds the whole reading's.
  if prepared ~= nil and prepared.from == snapshot then return true end
  if snapshot == nil or origin == nil then return false end
  local b = building
  if b == nil or b.from ~= snapshot then
    local lat0 = origin:lat()
    local scale_n = 0.011131884502145034          -- m per 1e-7 degree of latitude
    b = {from = snapshot, k = 1, out = new_points(), after = false, lat0 = lat0, lng0 = origin:lng(),
         scale_n = scale_n, scale_e = scale_n * math.cos(math.rad(lat0 * 1e-7))}
    building = b
  end
  local r = b.from
  local last = math.min(#r.i, b.k + BUILD_CHUNK - 1)
  for k = b.k, last do
    local cmd = r.cmd[k]
    if cmd == CMD_SCRIPT_TIME then
      b.after = true
    elseif b.after and cmd == CMD_SCRIPT_MESSAGE then
      b.arr, b.dep = r.p2[k], math.max(r.p2[k], r.p3[k])
    elseif b.after and cmd < NAV_LAST then
      if b.arr ~= nil then
        local L = b.out
        local j = L.count + 1
        L.count = j
        L.idx[j], L.cmd[j], L.arr[j], L.dep[j] = r.i[k], cmd, b.arr, b.dep
        L.n[j], L.e[j] = (r.x[k] - b.lat0) * b.scale_n, (r.y[k] - b.lng0) * b.scale_e
        if j > 1 then set_tangent(L, j - 1) end
      end
      b.arr, b.dep = nil, nil
    end
  end
  b.k = last + 1
  if b.k <= #r.i then return false end
  if b.out.count > 0 then set_tangent(b.out, b.out.count) end
  prepared, building = {from = r, legs = b.out}, nil
  return true
end

local function cubic(x0, v0, x1, v1, T, u)
  -- Position, velocity and acceleration at fraction u of a cubic Hermite segment of T s.
  local u2, u3 = u * u, u * u * u
  local x = (2 * u3 - 3 * u2 + 1) * x0 + (u3 - 2 * u2 + u) * T * v0 + (-2 * u3 + 3 * u2) * x1 + (u3 - u2) * T * v1
  local v = ((6 * u2 - 6 * u) * x0 + (3 * u2 - 4 * u + 1) * T * v0 + (-6 * u2 + 6 * u) * x1 + (3 * u2 - 2 * u) * T * v1) / T
  local acc = ((12 * u - 6) * x0 + (6 * u - 4) * T * v0 + (-12 * u + 6) * x1 + (6 * u - 2) * T * v1) / (T * T)
  return x, v, acc
end

local function target_at(t)
  -- The planned position (n, e m), velocity (m/s) and acceleration (m/s^2) at mission time t,
  -- and the index of the leg's end.
  local L = legs
  if t < L.dep[1] then return L.n[1], L.e[1], 0.0, 0.0, 0.0, 0.0, 1 end
  for k = cursor, L.count do
    local a = k - 1
    if t < L.arr[k] then
      cursor = k
      local T = math.max(0.05, L.arr[k] - L.dep[a])
      local u = math.max(0.0, math.min(1.0, (t - L.dep[a]) / T))
      local n, vn, an = cubic(L.n[a], L.vn[a], L.n[k], L.vn[k], T, u)
      local e, ve, ae = cubic(L.e[a], L.ve[a], L.e[k], L.ve[k], T, u)
      return n, e, vn, ve, an, ae, k
    end
    if t < L.dep[k] then
      cursor = k
      return L.n[k], L.e[k], 0.0, 0.0, 0.0, 0.0, k
    end
  end
  local last = L.count
  return L.n[last], L.e[last], 0.0, 0.0, 0.0, 0.0, last
end

local function report(t, ms, lag, k)
  if last_report_ms == nil or ms - last_report_ms >= REPORT_MS then
    gcs:send_named_float('WTK_LAG', lag)
    last_report_ms = ms
  end
  if last_log_ms == nil or ms - last_log_ms >= LOG_MS then
    logger:write('WTK', 'T,Lag,Idx', 'ffH', t, lag, legs.idx[k])
    last_log_ms = ms
  end
  if lag > get('WARN_M') and (last_warn_ms == nil or ms - last_warn_ms >= WARN_REPEAT_MS) then
    gcs:send_text(SEV_WARNING, string.format('WTK %.1f m behind the plan at %.0f s', lag, t))
    last_warn_ms = ms
  end
end

local function track(id, ms)
  local origin = ahrs:get_origin()
  local here = ahrs:get_relative_position_NED_origin()
  if origin == nil or here == nil then return end
  if id ~= track_id then
    local first = track_id == nil
    if first and (snapshot == nil or snapshot.count ~= mission:num_commands()) then
      read_some(ms)  -- not read yet (a mission sent just before the start): hold until it is
      return
    end
    if first and not build_some(origin) then return end
    track_id = id
    if first then
      -- Reading the mission can hold the start for a moment: the target starts that late and
      -- wins it back over CATCH_UP_S (a few percent faster than planned), so the vehicle is not
      -- sent chasing a target already metres ahead.
      legs = prepared.legs
      cursor = 2
      alt_d = here:z()
      landing = false
      start_delay_s = (ms - t0_ms) / 1000.0
    end
    if legs.count < 2 then
      gcs:send_text(SEV_WARNING, 'WTK: no timed path after NAV_SCRIPT_TIME')
      vehicle:nav_script_time_done(id)
      return
    end
    gcs:send_text(SEV_INFO, string.format('WTK: tracking %d timed points from %.1f s', legs.count, (ms - t0_ms) / 1000.0))
  end
  if get('ENABLE') < 0.5 then
    vehicle:nav_script_time_done(id)
    return
  end
  local t = (ms - t0_ms) / 1000.0
  local t_plan = t - start_delay_s * math.max(0.0, 1.0 - t / CATCH_UP_S)
  local n, e, vn, ve, an, ae, k = target_at(t_plan)
  if t < CATCH_UP_S then
    local rate = 1.0 + start_delay_s / CATCH_UP_S
    vn, ve, an, ae = vn * rate, ve * rate, an * rate * rate, ae * rate * rate
  end
  local pos, vel, acc = Vector3f(), Vector3f(), Vector3f()
  pos:x(n)
  pos:y(e)
  pos:z(alt_d)
  vel:x(vn)
  vel:y(ve)
  vel:z(0.0)
  acc:x(an)
  acc:y(ae)
  acc:z(0.0)
  if not vehicle:set_target_posvelaccel_NED(pos, vel, acc, false, 0, false, 0, false) then
    report_error('target refused')
  end
  local dn, de = n - here:x(), e - here:y()
  local lag = math.sqrt(dn * dn + de * de)
  report(t, ms, lag, k)
  local last = legs.count
  if not landing and k == last and t_plan >= legs.arr[last] and lag <= get('ARRIVE_M') then
    landing = true
    -- The landing point (or the last point) on time: the mission takes over from here.
    local to = legs.cmd[last] == CMD_LAND and legs.idx[last] or legs.idx[last] + 1
    if not mission:set_current_cmd(to) then
      vehicle:nav_script_time_done(id)
    end
    gcs:send_text(SEV_INFO, string.format('WTK: path done at %.1f s (plan %.1f s)', t, legs.arr[last]))
  end
end

local function step()
  local ms = now_ms()
  if vehicle:get_mode() ~= MODE_AUTO or mission:state() ~= mission.MISSION_RUNNING then
    running = false
    read_some(ms)  -- keep a fresh reading of the mission, and its timed points, for the start
    build_some(ahrs:get_origin())
    return
  end
  if not running then
    running = true
    -- A start (MISSION_START, or AUTO from the top of the mission) is mission time 0; AUTO
    -- again further on is a resume, on the same clock.
    if t0_ms == nil or mission:get_current_nav_index() <= 2 then
      t0_ms, track_id = ms, nil
    end
  end
  local id, cmd = vehicle:nav_script_time()
  if id ~= nil and cmd == TRACK_CMD and arming:is_armed() then
    track(id, ms)
  end
end

local function update()
  local ok, err = pcall(step)
  if not ok then report_error(err) end
  return update, PERIOD_MS
end

local ok, err = pcall(function()
  if not declare_params() then
    report_error('cannot add WTK_ params (key 74 taken?)')
  end
  gcs:send_text(SEV_INFO, 'WSN time-keeper script running')
end)
if not ok then report_error(err) end
return update, PERIOD_MS
