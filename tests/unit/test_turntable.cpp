#include <gtest/gtest.h>
#include <modbus/modbus.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <atomic>
#include <cerrno>
#include <set>
#include <thread>

#include "hilbench/core/serial.hpp"
#include "hilbench/turntable/client.hpp"
#include "hilbench/turntable/registers.hpp"
#include "hilbench/turntable/sim.hpp"

using namespace hilbench;
using namespace hilbench::turntable;

namespace {
AxisCommand move(double target, double rate, double accel) {
  AxisCommand c;
  c.command = Command::kMove;
  c.target_deg = target, c.rate_dps = rate, c.accel_dps2 = accel;
  return c;
}
}  // namespace

TEST(AxisLimitsCheck, RefusalNamesAxisValueAndLimit) {
  const auto lim = default_table_limits();
  const auto v = check_command(lim[1], 1, move(95, 50, 100));
  ASSERT_TRUE(v.has_value());
  EXPECT_EQ(v->code, Fault::kPositionLimit);
  EXPECT_NE(v->message.find("pitch"), std::string::npos);
  EXPECT_NE(v->message.find("95.000"), std::string::npos);
  EXPECT_NE(v->message.find("90.000"), std::string::npos);
  EXPECT_TRUE(check_command(lim[0], 0, move(1000, 50, 100)) == std::nullopt);  // roll is continuous
  EXPECT_TRUE(check_command(lim[2], 2, move(0, 250, 100)).has_value());        // rate
}

TEST(AxisDynamics, TrapezoidalMoveObeysRateAndAccelerationLimits) {
  AxisDynamics ax(default_table_limits()[1]);
  ASSERT_FALSE(ax.apply(move(60, 50, 100), 0, 1).has_value());
  double last_rate = 0, t = 0, max_rate = 0;
  for (; t < 5; t += 0.001) {
    ax.advance(t);
    max_rate = std::max(max_rate, std::abs(ax.rate_dps()));
    EXPECT_LE(std::abs(ax.rate_dps() - last_rate), 100 * 0.001 * 2.6);
    last_rate = ax.rate_dps();
  }
  EXPECT_LE(max_rate, 50 + 1e-9);
  EXPECT_DOUBLE_EQ(ax.position_deg(), 60);
  EXPECT_EQ(ax.mode(), Mode::kIdle);
}

class ModbusTable : public ::testing::Test {
 protected:
  core::WallClock clock{20.0};
  SimulatedTable table{default_table_limits(), clock};
  ModbusTableServer server{table};
  void SetUp() override { server.start(); }
};

TEST_F(ModbusTable, ClientMovesTheTableAndReadsItBack) {
  auto c = make_turntable_client(server.uri());
  c->connect(0);
  EXPECT_DOUBLE_EQ(c->limits()[1].max_deg, 90);
  c->command(1, move(30, 100, 200));
  c->command(2, move(-45, 100, 200));
  TableState s;
  for (int i = 0; i < 400; ++i) {
    s = c->poll();
    if (s.axes[1].in_position() && s.axes[2].in_position() && s.axes[2].position_deg == -45) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  EXPECT_DOUBLE_EQ(s.axes[1].position_deg, 30);
  EXPECT_DOUBLE_EQ(s.axes[2].position_deg, -45);
  EXPECT_THROW(c->command(1, move(120, 50, 100)), LimitError);  // refused before sending
}

TEST_F(ModbusTable, ServerRefusesACommandBeyondLimitsFromAnyClient) {
  // A bare libmodbus client, writing the register map by hand (REGISTERS.md), bypassing our checks.
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", server.port());
  ASSERT_EQ(modbus_connect(ctx), 0);
  uint16_t remote = 1;
  ASSERT_EQ(modbus_write_registers(ctx, regs::kHoldRemote, 1, &remote), 1);
  uint16_t h[regs::kCmdCount] = {};
  regs::put_i32(h + regs::kCmdTarget, 120000);  // pitch to 120 deg: beyond +/-90
  regs::put_i32(h + regs::kCmdRate, 50000);
  regs::put_i32(h + regs::kCmdAccel, 100000);
  h[regs::kCmdCommand] = static_cast<uint16_t>(Command::kMove);
  const uint16_t base = regs::kHoldAxisBase + 1 * regs::kHoldAxisStride;
  EXPECT_EQ(modbus_write_registers(ctx, base, regs::kCmdCount, h), -1);
  EXPECT_EQ(errno, EMBXILVAL);  // exception 03, illegal data value
  regs::put_i32(h + regs::kCmdTarget, 20000);
  EXPECT_EQ(modbus_write_registers(ctx, base, regs::kCmdCount, h), regs::kCmdCount);
  modbus_close(ctx);
  modbus_free(ctx);
}

// The watchdog trips at its timeout after the last heartbeat, not merely some time later: where the
// axis comes to rest says when (the controller's time, whatever the host's speed). The heartbeat
// of connect() comes between t0 and t1, so the move ran for between 3 - (t1 - t0) and 3 s.
TEST_F(ModbusTable, WatchdogStopsTheTableWhenTheHeartbeatStops) {
  auto c = make_turntable_client(server.uri());
  const double t0 = clock.now_s();
  c->connect(3.0);
  c->command(0, move(170, 20, 100));  // long move, no heartbeat
  const double t1 = clock.now_s();
  TableState s;
  for (int i = 0; i < 2000; ++i) {
    s = c->poll();
    if (s.axes[0].faulted() && s.axes[0].rate_dps == 0) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  EXPECT_TRUE(s.axes[0].faulted());
  EXPECT_EQ(s.axes[0].fault, Fault::kWatchdog);
  EXPECT_TRUE(s.table.watchdog_tripped);
  // 20 deg/s reached in 0.2 s at 100 deg/s^2 (2 deg), then 20 deg/s; stopping takes <= 2 deg.
  auto moved_deg = [](double t_s) { return t_s <= 0.2 ? 50 * t_s * t_s : 2 + 20 * (t_s - 0.2); };
  EXPECT_LE(s.axes[0].position_deg, moved_deg(3.0) + 2.5);
  EXPECT_GE(s.axes[0].position_deg, moved_deg(std::max(0.0, 3.0 - (t1 - t0))) - 0.5);
  EXPECT_THROW(c->command(0, move(0, 20, 100)), TurntableError);  // refused while faulted
}

// A run that ends (PASS or ERROR) hands the controller back: no watchdog fault waits for the
// next run (issue 15, point 7). Without release() the axes fault 0.5 s (25 ms here) later.
TEST_F(ModbusTable, AReleasedControllerDoesNotTripItsWatchdogAfterwards) {
  {
    auto c = make_turntable_client(server.uri());
    c->connect(0.5);
    c->command(0, move(30, 20, 100));
    c->stop_all();
    c->release();
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(150));  // 3 s of the controller's time
  SimulatedTable::Access acc(table);
  for (int a = 0; a < kAxes; ++a) EXPECT_EQ(acc.axis(a).fault(), Fault::kNone) << a;
}

TEST_F(ModbusTable, SilentControllerIsAClearTimeout) {
  auto c = make_turntable_client(server.uri());
  c->connect(0);
  server.faults().silent = true;
  try {
    c->poll();
    FAIL() << "expected TurntableError";
  } catch (const TurntableError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("registers 0x00FC..0x0129"), std::string::npos) << m;
    EXPECT_NE(m.find("3 tries"), std::string::npos) << m;
  }
}

// A simulated controller as RTU unit 7 on one end of a null-modem pty pair.
struct RtuTable {
  explicit RtuTable(double time_scale) : clock(time_scale) { server.start(); }
  core::WallClock clock;
  SimulatedTable table{default_table_limits(), clock};
  core::NullModem cable;
  ModbusTableServer server{table, parse_turntable_uri("modbus-rtu://" + cable.path_a() +
                                                      "?baud=115200&parity=E&unit=7")};
};

TEST(ModbusRtu, ClientDrivesTheSimulatorOverAPtyPairWithRealFraming) {
  RtuTable rtu(20.0);
  auto& cable = rtu.cable;
  auto c = make_turntable_client("modbus-rtu://" + cable.path_b() + "?baud=115200&parity=E&unit=7");
  c->connect(0);
  c->command(1, move(-25, 100, 200));
  TableState s;
  for (int i = 0; i < 400; ++i) {
    s = c->poll();
    if (s.axes[1].in_position() && s.axes[1].position_deg == -25) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  EXPECT_DOUBLE_EQ(s.axes[1].position_deg, -25);
  EXPECT_GT(cable.bytes_carried(), 500u);
  // A master addressing another unit gets no answer: the slave ID is on the wire.
  c.reset();  // one master on the line at a time
  auto other =
      make_turntable_client("modbus-rtu://" + cable.path_b() + "?baud=115200&parity=E&unit=8");
  try {
    other->connect(0);
    FAIL() << "unit 8 answered";
  } catch (const TurntableError& e) {
    EXPECT_NE(std::string(e.what()).find("no reply from modbus-rtu:"), std::string::npos)
        << e.what();
  }
}

TEST(TurntableUri, ParsesBothTransportsAndNamesWhatIsWrong) {
  const auto t = parse_turntable_uri("modbus-tcp://10.1.2.3:1502?unit=3");
  EXPECT_EQ(t.host, "10.1.2.3");
  EXPECT_EQ(t.port, 1502);
  EXPECT_EQ(t.unit, 3);
  const auto r = parse_turntable_uri("modbus-rtu:///dev/ttyUSB0?baud=115200&parity=N&unit=1");
  EXPECT_TRUE(r.rtu());
  EXPECT_EQ(r.device, "/dev/ttyUSB0");
  EXPECT_EQ(r.baud, 115200);
  EXPECT_THROW(parse_turntable_uri("modbus-rtu:///dev/ttyUSB0?parity=X"), std::invalid_argument);
  const auto c = parse_turntable_uri("can://can1?nodes=4,5,6");
  EXPECT_TRUE(c.can());
  EXPECT_EQ(c.interface, "can1");
  EXPECT_EQ(c.nodes, (std::array<int, 3>{4, 5, 6}));
  EXPECT_EQ(parse_turntable_uri("can://vcan0").nodes, (std::array<int, 3>{1, 2, 3}));
  EXPECT_THROW(parse_turntable_uri("can://vcan0?nodes=1,2"), std::invalid_argument);
  EXPECT_THROW(parse_turntable_uri("can://vcan0?nodes=1,1,2"), std::invalid_argument);
  EXPECT_THROW(parse_turntable_uri("can://vcan0?nodes=1,2,127"), std::invalid_argument);
  EXPECT_THROW(parse_turntable_uri("can://"), std::invalid_argument);
  EXPECT_THROW(parse_turntable_uri("serial://x"), std::invalid_argument);
  EXPECT_THROW(parse_turntable_uri("modbus-tcp://host:12x"), std::invalid_argument);
}

TEST_F(ModbusTable, StuckAxisLatchesAFollowingError) {
  auto c = make_turntable_client(server.uri());
  c->connect(0);
  server.faults().stuck_axis = 2;
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  c->command(2, move(90, 100, 200));
  TableState s;
  for (int i = 0; i < 200 && !s.axes[2].faulted(); ++i) {
    s = c->poll();
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  EXPECT_EQ(s.axes[2].fault, Fault::kFollowingError);
  EXPECT_DOUBLE_EQ(s.axes[2].position_deg, 0);
}

TEST(AxisDynamics, SettlesBeforeReportingInPosition) {
  AxisDynamics ax(default_table_limits()[1]);
  ASSERT_FALSE(ax.apply(move(10, 50, 100), 0, 1).has_value());
  bool seen_settling = false;
  for (double t = 0; t < 2; t += 0.001) {
    ax.advance(t);
    if (ax.mode() == Mode::kPosition && std::abs(ax.position_deg() - 10) < 0.01) {
      seen_settling = true;
      EXPECT_FALSE(ax.flags().in_position);
    }
  }
  EXPECT_TRUE(seen_settling);
  EXPECT_TRUE(ax.flags().in_position);
}

TEST_F(ModbusTable, StopAllBringsEveryMovingAxisToRestShortOfItsTarget) {
  auto c = make_turntable_client(server.uri());
  c->connect(0);
  c->command(0, move(170, 100, 200));
  c->command(2, move(-170, 100, 200));
  std::this_thread::sleep_for(std::chrono::milliseconds(20));  // 0.4 s simulated: under way
  c->stop_all();
  TableState s;
  for (int i = 0; i < 200; ++i) {
    s = c->poll();
    if (s.axes[0].mode == Mode::kIdle && s.axes[2].mode == Mode::kIdle) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  for (int a : {0, 2}) {
    EXPECT_EQ(s.axes[a].mode, Mode::kIdle) << a;
    EXPECT_EQ(s.axes[a].rate_dps, 0) << a;
    EXPECT_LT(std::abs(s.axes[a].position_deg), 120) << a;  // stopped, not arrived
    EXPECT_GT(std::abs(s.axes[a].position_deg), 5) << a;
  }
}

TEST_F(ModbusTable, ExceptionRepliesAreNamedWithTheRegisters) {
  auto c = make_turntable_client(server.uri());
  c->connect(0);
  server.faults().exception_code = MODBUS_EXCEPTION_SLAVE_OR_SERVER_BUSY;
  try {
    c->command(1, move(10, 50, 100));
    FAIL() << "expected TurntableError";
  } catch (const TurntableError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("writing pitch command"), std::string::npos) << m;
    EXPECT_NE(m.find("0x0210..0x021F"), std::string::npos) << m;
    EXPECT_NE(m.find("Slave device or server is busy"), std::string::npos) << m;
  }
}

TEST_F(ModbusTable, InjectedFaultBitLatchesUntilReset) {
  auto c = make_turntable_client(server.uri());
  c->connect(0);
  server.faults().fault_code = static_cast<int>(Fault::kRateLimit);
  server.faults().fault_axis = 0;
  TableState s;
  for (int i = 0; i < 100 && !s.axes[0].faulted(); ++i) {
    s = c->poll();
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  EXPECT_EQ(s.axes[0].fault, Fault::kRateLimit);
  AxisCommand reset;
  reset.command = Command::kFaultReset;
  c->command(0, reset);
  EXPECT_FALSE(c->poll().axes[0].faulted());
}

TEST(AxisDynamics, SineTracksItsAmplitudeNearTheAccelerationLimit) {
  // 60 deg at 0.5 Hz needs 592 deg/s^2 of the roll axis's 600: the demanding case of the acceptance
  // profile. After the one-period amplitude ramp the axis must follow the commanded swing.
  AxisDynamics ax(default_table_limits()[0]);
  AxisCommand c;
  c.command = Command::kSine;
  c.amplitude_deg = 60, c.frequency_hz = 0.5;
  ASSERT_FALSE(ax.apply(c, 0, 0).has_value());
  double hi = -1e9, lo = 1e9, peak = 0;
  for (double t = 0; t < 12; t += 0.001) {
    ax.advance(t);
    peak = std::max(peak, std::abs(ax.position_deg()));
    if (t > 6) hi = std::max(hi, ax.position_deg()), lo = std::min(lo, ax.position_deg());
  }
  EXPECT_NEAR(hi, 60, 0.6);
  EXPECT_NEAR(lo, -60, 0.6);
  EXPECT_LT(peak, 61);  // no start-up overshoot
}

// ---- CANopen framing (no bus needed): bytes as CiA 301 and CiA 402 define them ----
#include "hilbench/turntable/canopen.hpp"

TEST(CanOpen, SdoFramesHaveTheCia301Layout) {
  using namespace hilbench::turntable::canopen;
  using hilbench::turntable::can::to_string;
  // Upload request of 0x6041:00 to node 5; expedited downloads of 1, 2 and 4 bytes.
  EXPECT_EQ(to_string(sdo_upload(5, 0x6041, 0)), "605#4041600000000000");
  EXPECT_EQ(to_string(sdo_download(1, 0x6060, 0, 0x01, 1)), "601#2F60600001000000");
  EXPECT_EQ(to_string(sdo_download(1, 0x6040, 0, 0x000F, 2)), "601#2B4060000F000000");
  EXPECT_EQ(to_string(sdo_download(1, 0x607A, 0, 0xFFFFFC18u, 4)), "601#237A600018FCFFFF");
  EXPECT_EQ(to_string(sdo_abort(2, 0x2001, 0, 0x06090031)), "582#8001200031000906");
  // Replies parse back, including the unused-byte count of a 2-byte upload.
  const auto up = parse_sdo_reply(sdo_upload_reply(3, 0x6041, 0, 0x1237, 2));
  ASSERT_TRUE(up);
  EXPECT_EQ(up->kind, SdoReply::Kind::kUploaded);
  EXPECT_EQ(up->size, 2);
  EXPECT_EQ(up->value, 0x1237u);
  const auto ab = parse_sdo_reply(sdo_abort(3, 0x1000, 0, 0x06020000));
  ASSERT_TRUE(ab);
  EXPECT_EQ(ab->kind, SdoReply::Kind::kAbort);
  EXPECT_STREQ(sdo_abort_name(ab->value), "object does not exist in the object dictionary");
  const auto rq = parse_sdo_request(sdo_download(1, 0x6040, 0, 0x000F, 2));
  ASSERT_TRUE(rq);
  EXPECT_FALSE(rq->upload);
  EXPECT_EQ(rq->size, 2);
  EXPECT_EQ(rq->value, 0x000Fu);
  hilbench::turntable::can::Frame seven = sdo_upload(1, 0x1000, 0);
  seven.len = 7;  // SDOs are always 8 bytes: a short one is refused, not guessed at
  EXPECT_FALSE(parse_sdo_request(seven));
}

TEST(CanOpen, Cia402StateMachineFollowsTheStandardPath) {
  using namespace hilbench::turntable::canopen;
  DriveState s = DriveState::kSwitchOnDisabled;
  EXPECT_FALSE(next_state(s, cw::kEnableOperationCmd, 0));  // no shortcut from switch on disabled
  s = *next_state(s, cw::kShutdown, 0);
  EXPECT_EQ(s, DriveState::kReadyToSwitchOn);
  s = *next_state(s, cw::kSwitchOnCmd, cw::kShutdown);
  EXPECT_EQ(s, DriveState::kSwitchedOn);
  s = *next_state(s, cw::kEnableOperationCmd, cw::kSwitchOnCmd);
  EXPECT_EQ(s, DriveState::kOperationEnabled);
  EXPECT_EQ(*next_state(s, cw::kQuickStopCmd, 0x0F), DriveState::kQuickStopActive);
  EXPECT_EQ(*next_state(s, cw::kDisableVoltage, 0x0F), DriveState::kSwitchOnDisabled);
  // Fault reset acts on the rising edge of bit 7 only.
  EXPECT_EQ(*next_state(DriveState::kFault, cw::kFaultReset, 0), DriveState::kSwitchOnDisabled);
  EXPECT_FALSE(next_state(DriveState::kFault, cw::kFaultReset, cw::kFaultReset));
  // Statusword patterns of CiA 402 (bits 0-3, 5, 6) decode to their states, whatever else is set.
  EXPECT_EQ(drive_state(0x0250), DriveState::kSwitchOnDisabled);
  EXPECT_EQ(drive_state(0x0231), DriveState::kReadyToSwitchOn);
  EXPECT_EQ(drive_state(0x0233), DriveState::kSwitchedOn);
  EXPECT_EQ(drive_state(0x1637), DriveState::kOperationEnabled);
  EXPECT_EQ(drive_state(0x0217), DriveState::kQuickStopActive);
  EXPECT_EQ(drive_state(0x0608), DriveState::kFault);
  for (DriveState d :
       {DriveState::kSwitchOnDisabled, DriveState::kReadyToSwitchOn, DriveState::kSwitchedOn,
        DriveState::kOperationEnabled, DriveState::kQuickStopActive, DriveState::kFault})
    EXPECT_EQ(drive_state(state_bits(d)), d) << drive_state_name(d);
}

TEST(CanOpen, EmcyAndFrameText) {
  using namespace hilbench::turntable;
  const auto f = canopen::emcy(7, {0x8611, 0x01});
  EXPECT_EQ(can::to_string(f), "087#1186010000000000");
  EXPECT_EQ(canopen::parse_emcy(f)->code, 0x8611);
  EXPECT_EQ(canopen::fault_for_emcy(0x8611), Fault::kFollowingError);
  EXPECT_EQ(canopen::fault_for_emcy(0x1234), Fault::kDriveError);
  EXPECT_EQ(can::to_string(can::parse_frame("601#4000100000000000")), "601#4000100000000000");
  EXPECT_THROW(can::parse_frame("6010#00"), std::invalid_argument);
  EXPECT_THROW(can::parse_frame("601#0"), std::invalid_argument);
  EXPECT_THROW(can::parse_frame("601#zz"), std::invalid_argument);
}

// The name and code tables: every enumerator has its own entry, a value outside the enum gets the
// fallback, and each fault's EMCY code (CiA 402 / device-specific) names that fault back.
TEST(ModelNames, EveryEnumeratorHasItsNameAndEmcyCodesRoundTrip) {
  const Fault faults[] = {Fault::kNone,           Fault::kPositionLimit, Fault::kRateLimit,
                          Fault::kAccelLimit,     Fault::kWatchdog,      Fault::kEmergencyStop,
                          Fault::kFollowingError, Fault::kNotEnabled,    Fault::kDriveError};
  std::set<std::string> names;
  for (Fault f : faults) {
    names.insert(fault_name(f));
    EXPECT_EQ(canopen::fault_for_emcy(canopen::emcy_for_fault(f)), f) << fault_name(f);
  }
  EXPECT_EQ(names.size(), std::size(faults));
  EXPECT_STREQ(fault_name(Fault::kAccelLimit), "acceleration limit");
  EXPECT_STREQ(fault_name(static_cast<Fault>(42)), "unknown fault");
  EXPECT_EQ(canopen::emcy_for_fault(Fault::kFollowingError), 0x8611);  // CiA 402 following error
  EXPECT_STREQ(command_name(Command::kFaultReset), "fault reset");
  EXPECT_STREQ(command_name(static_cast<Command>(-1)), "unknown command");
  EXPECT_STREQ(mode_name(Mode::kStopping), "stopping");
  EXPECT_STREQ(canopen::mode_name(-1), "sine (manufacturer-specific)");
  EXPECT_STREQ(canopen::mode_name(2), "unsupported mode");
  EXPECT_STREQ(canopen::drive_state_name(canopen::DriveState::kFault), "fault");
  EXPECT_STREQ(canopen::sdo_abort_name(0x06020000),
               "object does not exist in the object dictionary");
  EXPECT_STREQ(canopen::emcy_name(0xFF42), "device specific");
}

// One table maps CiA 402 modes of operation to the model's commands and modes, for the client
// and the simulated drive alike; the numbers are CiA 402-2's (0x6060: 1 profile position, 3 profile
// velocity, 6 homing; negative values are manufacturer-specific).
TEST(CanOpen, ModesOfOperationMapBothWaysThroughOneTable) {
  using canopen::OpMode;
  EXPECT_EQ(static_cast<int>(canopen::op_mode_for(Command::kMove)), 1);
  EXPECT_EQ(static_cast<int>(canopen::op_mode_for(Command::kRate)), 3);
  EXPECT_EQ(static_cast<int>(canopen::op_mode_for(Command::kHome)), 6);
  EXPECT_LT(static_cast<int>(canopen::op_mode_for(Command::kSine)), 0);
  std::set<int> modes;
  for (const auto& m : canopen::kModeMappings) {
    const int8_t held = static_cast<int8_t>(m.op_mode);
    modes.insert(held);
    ASSERT_NE(canopen::mapping_of(held), nullptr) << canopen::mode_name(held);
    EXPECT_EQ(canopen::mapping_of(held)->command, m.command);
    EXPECT_EQ(canopen::op_mode_for(m.command), m.op_mode);
    EXPECT_EQ(canopen::axis_mode_of(held), m.axis_mode);
  }
  EXPECT_EQ(modes.size(), std::size(canopen::kModeMappings));
  // No mode (0) and an unsupported one (2, velocity mode) start nothing and show the axis idle.
  EXPECT_EQ(canopen::mapping_of(0), nullptr);
  EXPECT_EQ(canopen::mapping_of(2), nullptr);
  EXPECT_EQ(canopen::axis_mode_of(2), Mode::kIdle);
  EXPECT_THROW(canopen::op_mode_for(Command::kStop), std::logic_error);
}

// The Modbus map only encodes the model's words: every one goes to its register value and back,
// and the numbers are REGISTERS.md's.
TEST(ModbusMap, EncodesTheModelsWordsAndBack) {
  using namespace regs;
  for (auto c : {Command::kNone, Command::kMove, Command::kRate, Command::kSine, Command::kStop,
                 Command::kEmergencyStop, Command::kHome, Command::kEnable, Command::kDisable,
                 Command::kFaultReset})
    EXPECT_EQ(decode_command(encode(c)), c) << command_name(c);
  EXPECT_EQ(encode(Command::kMove), 1);
  EXPECT_EQ(encode(Command::kFaultReset), 9);
  EXPECT_FALSE(decode_command(10).has_value());
  EXPECT_EQ(encode(Mode::kStopping), 5);
  EXPECT_EQ(decode_mode(encode(Mode::kHoming)), Mode::kHoming);
  EXPECT_EQ(encode(Fault::kFollowingError), 6);
  EXPECT_EQ(decode_fault(encode(Fault::kWatchdog)), Fault::kWatchdog);
  const AxisFlags f{true, false, true, false, true};
  EXPECT_EQ(encode(f), kStEnabled | kStInPosition | kStHomed);
  EXPECT_EQ(decode_flags(encode(f)), f);
}

// The simulated controller (issue 16, point 7): a client that sends one byte every 0.4 s does not
// starve the others (each client's frame is gathered on its own), and the command registers take
// commands only through the map's function codes; an unknown command is exception 03.
TEST(ModbusTableServer, ASlowClientStarvesNoOneAndOnlyTheMapsFunctionsWrite) {
  // Real time: the slow client stays connected for the whole count (a partial frame is dropped
  // after 2 s of the controller's time).
  core::WallClock clock{1.0};
  SimulatedTable table{default_table_limits(), clock};
  ModbusTableServer server{table};
  server.start();
  std::atomic<bool> done{false};
  std::thread slow([&] {
    const int s = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<uint16_t>(server.port()));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(::connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    const uint8_t frame[] = {0, 1, 0, 0, 0, 6, 1, 3, 0, 0, 0, 1};  // read 1 holding register
    for (size_t i = 0; i < sizeof frame && !done; ++i) {
      ::send(s, frame + i, 1, MSG_NOSIGNAL);
      for (int k = 0; k < 40 && !done; ++k)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    ::close(s);
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(100));  // the slow frame has begun
  auto c = make_turntable_client(server.uri());
  c->connect(0);
  int polls = 0;
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(1500);
  while (std::chrono::steady_clock::now() < until) {
    c->poll();
    ++polls;
  }
  done = true;
  slow.join();
  EXPECT_GT(polls, 30) << "polls in 1.5 s beside a client sending a byte every 0.4 s";
  c->release();  // the raw client below writes: the controller takes writes from its owner only

  modbus_t* m = modbus_new_tcp("127.0.0.1", server.port());
  ASSERT_EQ(modbus_connect(m), 0);
  const int command = regs::kHoldAxisBase + regs::kCmdCommand;
  EXPECT_EQ(modbus_mask_write_register(m, command, 0, 1), -1);  // 0x16
  EXPECT_EQ(errno, EMBXILFUN);
  uint16_t back[1] = {0};
  const uint16_t one[1] = {1};
  EXPECT_EQ(modbus_write_and_read_registers(m, command, 1, one, command, 1, back), -1);  // 0x17
  EXPECT_EQ(errno, EMBXILFUN);
  EXPECT_EQ(modbus_write_register(m, command, 99), -1);
  EXPECT_EQ(errno, EMBXILVAL);
  ASSERT_EQ(modbus_read_registers(m, command, 1, back), 1);
  EXPECT_EQ(back[0], 0) << "the command register took a write it should have refused";
  modbus_close(m);
  modbus_free(m);
}

// A request whose PDU is shorter than its function code says is refused with exception 03, never
// handed to libmodbus's reply (which would read the registers it declares beyond the frame).
TEST(ModbusTableServer, AShortPduIsExceptionThreeAndAWholeOneIsAnswered) {
  core::WallClock clock{1.0};
  SimulatedTable table{default_table_limits(), clock};
  ModbusTableServer server{table};
  // Write multiple registers: 100 declared, 200 bytes said, 2 sent.
  const std::vector<uint8_t> short_write = {0,    7,    0, 0,   0,   9, 1, 0x10,
                                            0x02, 0x00, 0, 100, 200, 0, 1};
  const auto ex = server.answer(short_write);
  ASSERT_EQ(ex.size(), 9u);
  EXPECT_EQ(ex[7], 0x90);  // the function code with its exception bit
  EXPECT_EQ(ex[8], MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE);
  const std::vector<uint8_t> read = {0, 8, 0, 0, 0, 6, 1, 0x03, 0x00, 0x00, 0, 2};
  const auto ok = server.answer(read);
  ASSERT_EQ(ok.size(), 13u);  // MBAP 7 + fn + byte count + 2 registers
  EXPECT_EQ(ok[1], 8);        // the transaction echoed
  EXPECT_EQ(ok[8], 4);
  EXPECT_TRUE(server.answer({0, 1, 0, 0}).empty()) << "no frame, no reply";
}

// The RTU path checks the register count before libmodbus too: libmodbus would sleep its response
// timeout and then flush the line, losing the request the master sent next.
TEST(ModbusRtu, ACountOutOfRangeIsRefusedAtOnceAndTheNextRequestIsAnswered) {
  RtuTable rtu(1.0);
  modbus_t* m = modbus_new_rtu(rtu.cable.path_b().c_str(), 115200, 'E', 8, 1);
  ASSERT_NE(m, nullptr);
  ASSERT_EQ(modbus_set_slave(m, 7), 0);  // libmodbus drops replies from another unit
  ASSERT_EQ(modbus_connect(m), 0);
  modbus_set_response_timeout(m, 2, 0);
  const uint8_t too_many[] = {7, MODBUS_FC_READ_HOLDING_REGISTERS, 0, 0, 0, 126};  // max 125
  const uint8_t two[] = {7, MODBUS_FC_READ_HOLDING_REGISTERS, 0, 0, 0, 2};
  ASSERT_GT(modbus_send_raw_request(m, too_many, sizeof too_many), 0);
  ASSERT_GT(modbus_send_raw_request(m, two, sizeof two), 0);  // before the first is answered
  uint8_t reply[MODBUS_RTU_MAX_ADU_LENGTH];
  ASSERT_EQ(modbus_receive_confirmation(m, reply), 5);  // unit, fn|0x80, code, CRC
  EXPECT_EQ(reply[1], 0x83);
  EXPECT_EQ(reply[2], MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE);
  ASSERT_EQ(modbus_receive_confirmation(m, reply), 9) << "the second request was lost";
  EXPECT_EQ(reply[2], 4);  // byte count of two registers
  modbus_close(m);
  modbus_free(m);
}

namespace {
// A Modbus controller that checks nothing: the map's identity and limits, every write taken.
// What the client sends it is what a real controller without its own checks would obey.
struct CredulousController {
  modbus_mapping_t* map =
      modbus_mapping_new(0, 0, regs::kHoldAxisBase + kAxes * regs::kHoldAxisStride,
                         regs::kInLimitBase + kAxes * regs::kInLimitStride);
  int listen_fd = -1, port = 0;
  std::atomic<bool> running{true};
  std::atomic<int> command_writes{0};
  std::thread th;
  explicit CredulousController(const TableLimits& lim) {
    map->tab_input_registers[regs::kInMagic] = regs::kMagic;
    map->tab_input_registers[regs::kInVersion] = regs::kMapVersion;
    for (int a = 0; a < kAxes; ++a) {
      uint16_t* l = map->tab_input_registers + regs::kInLimitBase + a * regs::kInLimitStride;
      regs::put_i32(l + regs::kLimMinPos, static_cast<int32_t>(lim[a].min_deg * 1000));
      regs::put_i32(l + regs::kLimMaxPos, static_cast<int32_t>(lim[a].max_deg * 1000));
      regs::put_i32(l + regs::kLimMaxRate, static_cast<int32_t>(lim[a].max_rate_dps * 1000));
      regs::put_i32(l + regs::kLimMaxAccel, static_cast<int32_t>(lim[a].max_accel_dps2 * 1000));
      l[regs::kLimContinuous] = lim[a].continuous;
    }
    modbus_t* ctx = modbus_new_tcp("127.0.0.1", 0);
    listen_fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ::bind(listen_fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
    ::listen(listen_fd, 4);
    socklen_t len = sizeof a;
    ::getsockname(listen_fd, reinterpret_cast<sockaddr*>(&a), &len);
    port = ntohs(a.sin_port);
    th = std::thread([this, ctx] {
      while (running) {
        const int c = ::accept(listen_fd, nullptr, nullptr);
        if (c < 0) break;
        modbus_set_socket(ctx, c);
        uint8_t q[MODBUS_TCP_MAX_ADU_LENGTH];
        for (int n; running && (n = modbus_receive(ctx, q)) > 0;) {
          const int hl = modbus_get_header_length(ctx);
          const int addr = (q[hl + 1] << 8) | q[hl + 2];
          if (q[hl] == MODBUS_FC_WRITE_MULTIPLE_REGISTERS && addr >= regs::kHoldAxisBase)
            ++command_writes;
          modbus_reply(ctx, q, n, map);
        }
        ::close(c);
      }
      modbus_free(ctx);
    });
  }
  ~CredulousController() {
    running = false;
    ::shutdown(listen_fd, SHUT_RDWR);
    ::close(listen_fd);
    th.join();
    modbus_mapping_free(map);
  }
};
}  // namespace

// The client's own limit check, on every axis and for every kind of limit, against a controller
// that would obey anything (issue 36: a client skipping one axis's check passed every test, the
// simulated controller checking again behind it).
TEST(ModbusClient, RefusesEveryAxisAndLimitKindBeforeSendingAnything) {
  // A position window on every axis, and an acceleration limit high enough that a sine can break
  // its rate limit alone (each case must be refused for its own limit, not another's).
  TableLimits lim;
  for (auto& l : lim) l = AxisLimits{-90, 90, false, 100, 5000};
  lim[2] = AxisLimits{-170, 175, false, 120, 6000};
  CredulousController ctl(lim);
  auto c = make_turntable_client("modbus-tcp://127.0.0.1:" + std::to_string(ctl.port) + "?unit=1");
  c->connect(0);
  for (int a = 0; a < kAxes; ++a) {
    const AxisLimits& l = lim[a];
    // What each case breaks, and the words of its refusal.
    const double sine_accel_hz = std::sqrt(1.1 * l.max_accel_dps2 / 0.1) / (2 * M_PI);
    const std::vector<std::pair<std::string, AxisCommand>> beyond = {
        {"outside the window",
         {.command = Command::kMove, .target_deg = l.max_deg + 1, .rate_dps = 1, .accel_dps2 = 1}},
        {"outside the window",
         {.command = Command::kMove, .target_deg = l.min_deg - 1, .rate_dps = 1, .accel_dps2 = 1}},
        {"deg/s is outside",
         {.command = Command::kMove,
          .target_deg = 0,
          .rate_dps = l.max_rate_dps * 1.01,
          .accel_dps2 = 1}},
        {"acceleration",
         {.command = Command::kMove,
          .target_deg = 0,
          .rate_dps = 1,
          .accel_dps2 = l.max_accel_dps2 * 1.01}},
        // 10 deg at 1.1 x the rate limit: its peak acceleration (1.21 R^2 / 10) within the limit.
        {"sine peak rate",
         {.command = Command::kSine,
          .rate_dps = 0,
          .accel_dps2 = 0,
          .amplitude_deg = 10,
          .frequency_hz = l.max_rate_dps / (2 * M_PI * 10) * 1.1}},
        // 0.1 deg at 1.1 x the acceleration limit: its peak rate within the limit.
        {"sine peak acceleration",
         {.command = Command::kSine,
          .rate_dps = 0,
          .accel_dps2 = 0,
          .amplitude_deg = 0.1,
          .frequency_hz = sine_accel_hz}},
        {"sine swing",
         {.command = Command::kSine,
          .target_deg = l.max_deg - 1,
          .rate_dps = 0,
          .accel_dps2 = 0,
          .amplitude_deg = 2,
          .frequency_hz = 0.01}},
    };
    for (const auto& [kind, cmd] : beyond) {
      const int before = ctl.command_writes.load();
      try {
        c->command(a, cmd);
        ADD_FAILURE() << kAxisNames[a] << " " << kind << ": not refused";
      } catch (const LimitError& e) {
        EXPECT_NE(std::string(e.what()).find(kind), std::string::npos)
            << kAxisNames[a] << ": refused for another limit: " << e.what();
      }
      EXPECT_EQ(ctl.command_writes.load(), before) << kAxisNames[a] << " " << kind << ": sent";
    }
    // Within every limit: sent (the controller obeys).
    const int before = ctl.command_writes.load();
    c->command(a, {.command = Command::kMove,
                   .target_deg = l.max_deg - 1,
                   .rate_dps = l.max_rate_dps / 2,
                   .accel_dps2 = l.max_accel_dps2 / 2});
    EXPECT_EQ(ctl.command_writes.load(), before + 1) << kAxisNames[a];
  }
}
