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

local function step()
  local t = now_ms()
  while true do
    local time_ms, p1, p2, p3 = mission_receive()
    if time_ms == nil then break end
    local start = time_ms:toint()
    -- Windows that were over before this one began are closed first, so the reports keep order.
    close_windows(start)
    open_window(start, p1, p2, p3)
  end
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
