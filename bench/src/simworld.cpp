#include "hilbench/bench/simworld.hpp"

#include <cmath>

#include "hilbench/analysis/attitude.hpp"
#include "hilbench/analysis/field.hpp"

namespace hilbench::bench {

SimWorld::SimWorld(const SimConfig& cfg, core::Clock& clock, const analysis::ReferenceField& field,
                   uint64_t seed, const std::string& table_listen)
    : cfg_(cfg), clock_(clock) {
  const double year = analysis::fractional_year(cfg.site.date);
  const auto f =
      field.at(cfg.site.lat_deg, cfg.site.lon_deg, cfg.site.alt_msl_m + cfg.site.geoid_sep_m, year);
  h_n_gauss_ = Eigen::Vector3d(f.north_nT, f.east_nT, f.down_nT) * 1e-5;  // 1 gauss = 1e5 nT
  table_ = std::make_unique<turntable::SimulatedTable>(cfg.table, clock);
  if (!table_listen.empty()) {
    const auto u = turntable::parse_turntable_uri(table_listen);
    if (!u.can())
      throw std::invalid_argument(
          "simulated table: " + table_listen +
          ": with --sim only can://INTERFACE can be chosen (the Modbus table serves on "
          "127.0.0.1 by itself)");
    can_ = std::make_unique<turntable::CanTableServer>(*table_, u.interface, u.nodes);
  } else {
    server_ = std::make_unique<turntable::ModbusTableServer>(*table_);
  }
  for (size_t i = 0; i < cfg.units.size(); ++i) {
    const MagUnitConfig& uc = cfg.units[i];
    auto unit = std::make_unique<Unit>();
    unit->cfg = uc;
    unit->mis = analysis::rotation_nb(uc.misalignment_deg.x(), uc.misalignment_deg.y(),
                                      uc.misalignment_deg.z());
    // The first unit's noise from the seed itself (a one-unit run as it always was), the others'
    // from the seed and their place.
    if (i == 0) {
      unit->rng.seed(seed);
    } else {
      std::seed_seq sq{seed, static_cast<uint64_t>(i)};
      unit->rng.seed(sq);
    }
    Unit& u = *unit;
    units_.push_back(std::move(unit));
    const auto& model = sensors::magnetometer_model(uc.model);
    sensors::MagSimConfig sc{uc.serial_number, uc.bus.empty() ? 0 : uc.device_id,
                             uc.format,        uc.rate_hz,
                             uc.baud,          [this, &u](double t) { return sensor_field(u, t); }};
    sc.frame_error_rate = uc.frame_error_rate;
    sc.seed = seed + i;
    if (uc.bus.empty()) {
      mags_.push_back(model.simulate(clock, sc));
    } else {
      auto& line = lines_[uc.bus];
      if (!line) line = std::make_unique<core::SharedLine>(clock, uc.baud);
      mags_.push_back(model.simulate_on_line(clock, sc, *line));
    }
  }
  gnss_ = sensors::gnss_model(cfg.gnss_model).simulate(clock, cfg.site, seed);
}

SimWorld::~SimWorld() {
  stop();
}

void SimWorld::start() {
  if (can_)
    can_->start();
  else
    server_->start();
  for (auto& [name, line] : lines_) line->start();
  for (auto& m : mags_) m->start();
  gnss_->start();
}

void SimWorld::stop() {
  for (auto& [name, line] : lines_) line->stop();
  for (auto& m : mags_) m->stop();
  if (gnss_) gnss_->stop();
  if (server_) server_->stop();
  if (can_) can_->stop();
}

std::array<double, 3> SimWorld::sensor_field(Unit& u, double t_s) {
  const auto att = table_->attitude_deg(t_s);
  const Eigen::Matrix3d R_nb = analysis::rotation_nb(att[0], att[1], att[2]);
  // Sensor frame = table body frame turned by the mounting misalignment.
  const Eigen::Vector3d h_sensor = u.mis.transpose() * (R_nb.transpose() * h_n_gauss_);
  const MagUnitConfig& c = u.cfg;
  Eigen::Vector3d m = c.soft_iron * h_sensor + c.hard_iron_gauss;
  // Each unit's simulator thread alone draws from its generator.
  std::normal_distribution<double> unit(0.0, 1.0);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  for (int i = 0; i < 3; ++i) m(i) += c.noise_gauss * unit(u.rng);
  if (u01(u.rng) < c.jump_rate) {
    Eigen::Vector3d d(unit(u.rng), unit(u.rng), unit(u.rng));
    if (d.norm() == 0) d = Eigen::Vector3d::UnitX();
    m += c.jump_gauss * d.normalized();
  }
  return {m.x(), m.y(), m.z()};
}

}  // namespace hilbench::bench
