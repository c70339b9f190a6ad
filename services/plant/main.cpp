// mrac-plant: the digital twin served over DDS in lockstep, virtual time. Each
// DaqCommand (k, u) is answered with the ADC sample at k+1; a start command resets the
// twin and is answered with the ADC sample at 0. Payload-change commands take effect at
// their sample index; the true state is published on its own topic for validation.
#include <chrono>
#include <memory>

#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "service_main.hpp"
#include "sim/experiment.hpp"
#include "twin/twin.hpp"

namespace msg = nanomrac::msg;
namespace nd = nanomrac::dds;
using namespace std::chrono_literals;

int main(int argc, char** argv) {
  CLI::App app{"mrac-plant — the nanomrac digital twin served over DDS (lockstep, virtual time)"};
  nanomrac::services::CommonArgs args;
  nanomrac::services::add_common(app, args);
  CLI11_PARSE(app, argc, argv);
  nanomrac::config::ServiceConfig cfg;
  if (!nanomrac::services::load(args, cfg, "mrac-plant")) return 2;
  nanomrac::services::install_signal_handlers();
  try {
    const nanomrac::twin::TwinParams tp = nanomrac::sim::twin_params(cfg.sim);
    nd::Participant part(cfg.domain, "mrac-plant", cfg.participant_profile());
    nd::Reader<msg::DaqCommand, msg::DaqCommandPubSubType> commands(part, "nanomrac/daq/command", "daq_reader");
    nd::Writer<msg::DaqSample, msg::DaqSamplePubSubType> samples(part, "nanomrac/daq/sample", "daq_writer");
    nd::Writer<msg::PlantTruth, msg::PlantTruthPubSubType> truth(part, "nanomrac/plant/truth", "status_writer");
    nd::Reader<msg::Command, msg::CommandPubSubType> control(part, "nanomrac/command", "state_reader");
    spdlog::info("mrac-plant: domain {}, {} twin, waiting for the loop", part.domain(),
                 tp.mode == nanomrac::twin::TwinParams::Mode::kIdeal ? "ideal" : "full");

    std::unique_ptr<nanomrac::twin::DigitalTwin> twin;
    std::uint64_t payload_at = UINT64_MAX;
    msg::DaqCommand cmd;
    msg::Command c;
    std::uint64_t served = 0;
    while (!nanomrac::services::g_stop.load()) {
      while (control.take(c)) {
        if (c.kind() == msg::CMD_PAYLOAD_ON || c.kind() == msg::CMD_PAYLOAD_OFF) {
          if (twin && c.kind() == msg::CMD_PAYLOAD_OFF) twin->set_payload(false);
          else payload_at = c.at_k();
          spdlog::info("mrac-plant: payload {} at sample {}", c.kind() == msg::CMD_PAYLOAD_ON ? "on" : "off", c.at_k());
        }
      }
      if (!commands.take(cmd, 100ms)) continue;
      msg::DaqSample out;
      if (cmd.start()) {
        twin = std::make_unique<nanomrac::twin::DigitalTwin>(tp);
        out.k(0);
        out.y(twin->read_adc());
        samples.write(out);
        spdlog::info("mrac-plant: run started");
        continue;
      }
      if (!twin) {
        spdlog::warn("mrac-plant: DAC command for sample {} before a start command: ignored", cmd.k());
        continue;
      }
      if (cmd.k() != twin->sample()) {
        spdlog::warn("mrac-plant: DAC command for sample {}, expected {}: ignored", cmd.k(), twin->sample());
        continue;
      }
      if (twin->sample() == payload_at) twin->set_payload(true);
      twin->write_dac(cmd.u());
      out.k(twin->sample());
      out.y(twin->read_adc());
      samples.write(out);
      if (++served % 400 == 0) {
        msg::PlantTruth t;
        t.k(twin->sample());
        t.position(twin->true_position());
        t.amplifier_v(twin->amplifier_voltage());
        t.payload(twin->payload());
        t.b0(twin->stage().b0);
        t.a1(twin->stage().a1);
        t.a0(twin->stage().a0);
        truth.write(t);
      }
    }
    spdlog::info("mrac-plant: stopped after {} samples", served);
    return 0;
  } catch (const std::exception& e) {
    spdlog::error("mrac-plant: {}", e.what());
    return 1;
  }
}
