-- wsn_wakeup.lua: UAV 1's sensor wake-up windows for the wsn-mission exporter (ArduPilot Lua 5.3).
--
-- The exporter puts a MAV_CMD_DO_SEND_SCRIPT_MESSAGE (217) in UAV 1's mission where a sensor's
-- window opens: param1 = sensor id, param2 = window length (s), param3 = the window's planned
-- start (s from mission start, t = 0 at the launch-point waypoint). ArduPilot hands each one to
-- scripts when the mission runs it; mission_receive() returns (time_ms, param1, param2, param3,
-- param4). This script holds an output on for each window, from the moment the mission ran the
-- command for param2 seconds, and reports the wake-up as STATUSTEXT ("WSN wake sensor 3 for 51 s"),
-- NAMED_VALUE_FLOAT WSN_WAKE = sensor (WSN_END = sensor when the window ends) and a DataFlash
-- WSNW record (Sensor, Win, Plan, On).
--
-- Parameters (declared here, so they exist once the script has run after a boot with SCR_ENABLE 1):
--   WSN_ENABLE   1     0: take the messages off the queue and ignore them
--   WSN_OUT_TYPE 0     0 report only, 1 relay, 2 servo output by function, 3 servo channel override
--   WSN_RELAY    0     relay instance for type 1 (0 = RELAY1, as DO_SET_RELAY numbers them)
--   WSN_SERVO_FN 94    servo function for type 2 (94 = Script 1: set SERVOn_FUNCTION 94 on the pin)
--   WSN_SERVO_CH 9     output channel SERVOn for type 3 (1-based)
--   WSN_PWM_ON   1900  servo PWM (us) during a window
--   WSN_PWM_OFF  1100  servo PWM (us) outside windows
--
--   WSN_CLOCK    1     1: open each window at its planned start on the mission clock (below)
--
-- By the clock: mission time 0 is the moment the vehicle is first seen in AUTO with its mission
-- running (the ground station's MISSION_START after a GUIDED take-off; AUTO again further on is a
-- resume on the same clock). Then the script reads every wake-up of the mission at once and opens
-- each window at its planned start (param3), whether or not the mission runs that item (a
-- vehicle flown by wsn_timekeeper.lua in a NAV_SCRIPT_TIME never runs them); the message the
-- mission may still send for a window already open is dropped. A window without a planned start
-- (param3 < 0), and any message while there is no mission clock, opens when the mission runs it.
--
-- Windows that overlap (the next wake-up runs before the previous window is over, e.g. a copter a
-- little ahead of its plan) share the one output: it stays on until the last open window ends, and
-- each window's end is still reported at its own time. Every window ends by the clock, never by
-- the arrival of the next message.

local PERIOD_MS = 50
local PARAM_TABLE_KEY = 73     -- unique among the vehicle's scripts (0-200)
local PARAM_PREFIX = 'WSN_'
local PARAMS = {               -- order is the table index: never reorder, only append
  {'ENABLE', 1},
  {'OUT_TYPE', 0},
  {'RELAY', 0},
  {'SERVO_FN', 94},
  {'SERVO_CH', 9},
  {'PWM_ON', 1900},
  {'PWM_OFF', 1100},
  {'CLOCK', 1},
}
local DEFAULTS = {}
for _, p in ipairs(PARAMS) do DEFAULTS[p[1]] = p[2] end

local OUT_NONE, OUT_RELAY, OUT_SERVO_FN, OUT_SERVO_CH = 0, 1, 2, 3
local SEV_ERROR, SEV_WARNING, SEV_INFO = 3, 4, 6
local ERROR_REPEAT_MS = 5000
-- A channel override lapses on its own this long after the last refresh, so a stalled script
-- cannot hold a servo on for a whole window.
local OVERRIDE_MAX_MS = 1000

local open = {}       -- windows being held: {sensor, start_ms, length_ms, plan_s}
local CMD_SCRIPT_MESSAGE = 217
local MODE_AUTO = 3
local clock_t0_ms = nil  -- millis() at mission time 0, nil before the mission starts
local in_auto = false    -- AUTO with the mission running, at the last step
local due = {}           -- the mission's wake-ups by planned start: {sensor, length_s, plan_s}
local READ_CHUNK = 25    -- mission items read per run
local REREAD_MS = 3000
local reading = nil      -- the read under way: {next, count, wakeups}
local snapshot = nil     -- the last whole read of the mission
local ready = false      -- due holds this start's wake-ups
local opened = {}        -- "sensor@plan_s" of the windows the clock opened
local active = nil    -- the output that is on: {type, target, pwm_off}, nil when off
local last_error, last_error_ms = nil, nil

local function now_ms()
  return millis():toint()
end

local function report_error(text)
  local t = now_ms()
  -- The file:line prefix of a Lua error would use up most of STATUSTEXT's 50 characters.
  text = string.gsub(tostring(text), '^[^:]*:%d+: ', '')
  -- The loop runs at 20 Hz: the same fault would otherwise flood the link.
  if text ~= last_error or last_error_ms == nil or t - last_error_ms >= ERROR_REPEAT_MS then
    gcs:send_text(SEV_ERROR, string.sub('WSN error: ' .. text, 1, 50))
    last_error, last_error_ms = text, t
  end
end

local function safely(f, ...)
  -- A report that fails (logging unavailable, say) must not hold up the output it reports.
  local ok, err = pcall(f, ...)
  if not ok then report_error(err) end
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

local function get(name)
  -- Undeclared (the table could not be added) reads as the default: report-only output.
  local v = param:get(PARAM_PREFIX .. name)
  if v == nil then return DEFAULTS[name] end
  return v
end

local function seconds(x)
  -- "51 s" for whole seconds, "2.5 s" otherwise: the text must stay short (50 characters).
  if math.abs(x - math.floor(x + 0.5)) < 0.05 then
    return string.format('%d', math.floor(x + 0.5))
  end
  return string.format('%.1f', x)
end

local function wanted_output()
  local kind = math.tointeger(math.floor(get('OUT_TYPE') + 0.5)) or OUT_NONE
  if kind == OUT_RELAY then
    return {type = kind, target = math.floor(get('RELAY') + 0.5)}
  elseif kind == OUT_SERVO_FN then
    return {type = kind, target = math.floor(get('SERVO_FN') + 0.5), pwm_on = math.floor(get('PWM_ON') + 0.5), pwm_off = math.floor(get('PWM_OFF') + 0.5)}
  elseif kind == OUT_SERVO_CH then
    return {type = kind, target = math.floor(get('SERVO_CH') + 0.5) - 1, pwm_on = math.floor(get('PWM_ON') + 0.5), pwm_off = math.floor(get('PWM_OFF') + 0.5)}
  end
  return nil
end

local function output_on(out, remaining_ms)
  if out.type == OUT_RELAY then
    if not relay:enabled(out.target) then
      report_error(string.format('relay %d is not enabled', out.target))
    end
    relay:on(out.target)
  elseif out.type == OUT_SERVO_FN then
    if SRV_Channels:find_channel(out.target) == nil then
      report_error(string.format('no output has SERVOn_FUNCTION %d', out.target))
    end
    SRV_Channels:set_output_pwm(out.target, out.pwm_on)
  elseif out.type == OUT_SERVO_CH then
    SRV_Channels:set_output_pwm_chan_timeout(out.target, out.pwm_on, math.max(1, math.min(remaining_ms, OVERRIDE_MAX_MS)))
  end
end

local function output_off(out)
  if out.type == OUT_RELAY then
    relay:off(out.target)
  elseif out.type == OUT_SERVO_FN then
    SRV_Channels:set_output_pwm(out.target, out.pwm_off)
  elseif out.type == OUT_SERVO_CH then
    -- A short override at the off value, then the channel is its SERVOn_FUNCTION's again.
    SRV_Channels:set_output_pwm_chan_timeout(out.target, out.pwm_off, PERIOD_MS * 2)
  end
end

local function log_window(w, on)
  logger:write('WSNW', 'Sensor,Win,Plan,On', 'IffB', w.sensor, w.length_ms / 1000.0, w.plan_s, on and 1 or 0)
end

local function report(w, on)
  if on then
    safely(gcs.send_text, gcs, SEV_INFO, string.format('WSN wake sensor %d for %s s (plan %s s)', w.sensor, seconds(w.length_ms / 1000.0), seconds(w.plan_s)))
    safely(gcs.send_named_float, gcs, 'WSN_WAKE', w.sensor)
  else
    safely(gcs.send_text, gcs, SEV_INFO, string.format('WSN sensor %d window end', w.sensor))
    safely(gcs.send_named_float, gcs, 'WSN_END', w.sensor)
  end
  safely(log_window, w, on)
end

local function end_of(w)
  return w.start_ms + w.length_ms
end

local function close_windows(t)
  local due, still = {}, {}
  for _, w in ipairs(open) do
    if t - end_of(w) >= 0 then table.insert(due, w) else table.insert(still, w) end
  end
  open = still
  -- A short window opened after a long one ends first: reports go in the order the windows end.
  table.sort(due, function(a, b) return end_of(a) < end_of(b) end)
  for _, w in ipairs(due) do
    report(w, false)
  end
end

local function remaining_ms(t)
  local left = 0
  for _, w in ipairs(open) do
    left = math.max(left, end_of(w) - t)
  end
  return left
end

local function drive_output(t)
  if #open == 0 then
    if active ~= nil then
      local out = active
      active = nil
      output_off(out)
    end
    return
  end
  local want = wanted_output()
  if active ~= nil and (want == nil or want.type ~= active.type or want.target ~= active.target) then
    -- The parameters changed under an open window: release the old output first.
    local out = active
    active = nil
    output_off(out)
  end
  if want == nil then return end
  if active == nil or want.type == OUT_SERVO_CH then
    -- A channel override is refreshed every loop so that it lapses at the window's end.
    output_on(want, remaining_ms(t))
    active = want
  end
end

local function open_window(time_ms, p1, p2, p3)
  local sensor = math.tointeger(p1)
  if sensor == nil or sensor < 1 then
    gcs:send_text(SEV_WARNING, 'WSN: ignored a message without a sensor id')
    return
  end
  if p2 == nil or p2 ~= p2 or p2 <= 0 or p2 == math.huge then
    gcs:send_text(SEV_WARNING, string.format('WSN: sensor %d: bad window length', sensor))
    return
  end
  local plan_s = p3
  if plan_s == nil or plan_s ~= plan_s then plan_s = -1.0 end
  if get('ENABLE') < 0.5 then
    gcs:send_text(SEV_INFO, string.format('WSN off: ignored wake sensor %d', sensor))
    return
  end
  local w = {sensor = sensor, start_ms = time_ms, length_ms = math.floor(p2 * 1000.0 + 0.5), plan_s = plan_s}
  table.insert(open, w)
  report(w, true)
end

local function key(sensor, plan_s)
  return string.format('%d@%.3f', sensor, plan_s)
end

local function read_some(t)
  -- Read READ_CHUNK more mission items into the pass under way; a finished pass becomes the
  -- wake-up list the clock starts from. A whole mission in one run could pass the instruction
  -- budget of a run (SCR_VM_I_COUNT, 10 000 by default); a pass starts again REREAD_MS after the
  -- last, at once when the item count changes.
  local n = mission:num_commands()
  if reading == nil then
    if snapshot ~= nil and snapshot.count == n and t - snapshot.done_ms < REREAD_MS then return end
    reading = {next = 1, count = n, wakeups = {}}
  elseif reading.count ~= n then
    reading = nil
    return
  end
  local last = math.min(n - 1, reading.next + READ_CHUNK - 1)
  for i = reading.next, last do
    local item = mission:get_item(i)
    if item ~= nil and item:command() == CMD_SCRIPT_MESSAGE then
      local sensor = math.floor(item:param1() + 0.5)
      if sensor >= 1 and item:param3() >= 0 and item:param2() > 0 then
        reading.wakeups[#reading.wakeups + 1] = {sensor = sensor, length_s = item:param2(), plan_s = item:param3()}
      end
    end
  end
  reading.next = last + 1
  if reading.next > n - 1 then
    table.sort(reading.wakeups, function(a, b) return a.plan_s < b.plan_s end)
    reading.done_ms = t
    snapshot, reading = reading, nil
  end
end

local function keep_clock(t)
  -- Mission time from the start of AUTO; nil when there is none (no vehicle bindings, or the
  -- clock is off).
  if get('CLOCK') < 0.5 or type(vehicle) ~= 'table' and type(vehicle) ~= 'userdata' then return end
  if vehicle:get_mode() ~= MODE_AUTO or mission:state() ~= mission.MISSION_RUNNING then
    in_auto = false
    read_some(t)  -- keep a fresh reading of the mission for the start
    return
  end
  if not in_auto then
    in_auto = true
    if clock_t0_ms == nil or mission:get_current_nav_index() <= 2 then
      clock_t0_ms, due, opened, ready = t, {}, {}, false
    end
  end
  if not ready then
    -- The wake-ups of the last whole reading of this mission (one sent just before the start
    -- is read now, and its windows open late by the time that takes).
    if snapshot == nil or snapshot.count ~= mission:num_commands() then
      read_some(t)
    end
    if snapshot ~= nil and snapshot.count == mission:num_commands() then
      for i, w in ipairs(snapshot.wakeups) do due[i] = w end
      ready = true
    end
  end
  while #due > 0 and (t - clock_t0_ms) / 1000.0 >= due[1].plan_s do
    local w = table.remove(due, 1)
    local start = clock_t0_ms + math.floor(w.plan_s * 1000.0 + 0.5)
    close_windows(start)
    opened[key(w.sensor, w.plan_s)] = true
    open_window(start, w.sensor, w.length_s, w.plan_s)
  end
end

local function step()
  local t = now_ms()
  while true do
    local time_ms, p1, p2, p3 = mission_receive()
    if time_ms == nil then break end
    local start = time_ms:toint()
    local sensor = math.tointeger(p1)
    if sensor == 0 then
      -- wsn_timekeeper.lua's timing mark, not a wake-up
    elseif sensor ~= nil and p3 ~= nil and opened[key(sensor, p3)] then
      opened[key(sensor, p3)] = nil  -- the clock opened this window already
    else
      -- Windows that were over before this one began are closed first, so the reports keep order.
      close_windows(start)
      open_window(start, p1, p2, p3)
    end
  end
  keep_clock(t)
  if get('ENABLE') < 0.5 then
    close_windows(math.huge)
  end
  close_windows(t)
  drive_output(t)
end

local function update()
  local ok, err = pcall(step)
  if not ok then
    report_error(err)
  end
  return update, PERIOD_MS
end

local function start()
  if not declare_params() then
    report_error('cannot add WSN_ params (key 73 taken?)')
  end
  local out = wanted_output()
  if out ~= nil then
    -- A known state before the first window: off.
    output_off(out)
  end
  gcs:send_text(SEV_INFO, string.format('WSN wake-up script running, output type %d', math.floor(get('OUT_TYPE') + 0.5)))
end

local ok, err = pcall(start)
if not ok then
  report_error(err)
end
return update, PERIOD_MS
