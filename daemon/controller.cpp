#include "daemon/controller.h"

#include "core/log.h"

namespace fro::daemon {

namespace {

using Clock = std::chrono::steady_clock;

nlohmann::json status_json(const Status& s) {
  return {{"code", std::string(error_code_name(s.code()))}, {"message", s.message()}};
}

// The commands each non-idle state still accepts (everything else is refused with the reason).
bool allowed_in_any_state(const std::string& cmd) {
  return cmd == "status" || cmd == "subscribe" || cmd == "cancel" || cmd == "shutdown" || cmd == "sim_fault" || cmd == "sim_truth";
}

}  // namespace

bool is_device_fault(const Status& status) {
  return status.code() == ErrorCode::kDisconnected || status.code() == ErrorCode::kDevice;
}

Controller::Controller(std::unique_ptr<Workbench> bench, Publish publish, ControllerOptions options)
    : bench_(std::move(bench)), publish_(std::move(publish)), options_(options) {
  state_.set_listener([this](State from, State to, const std::string& why) {
    publish_("state", {{"class", "STATE"}, {"from", state_name(from)}, {"to", state_name(to)}, {"why", why}}, std::nullopt);
  });
  jobs_ = std::make_unique<JobRunner>(
      [this](uint64_t id, const std::string& kind, double fraction, const std::string& message) {
        std::optional<ClientId> client;
        {
          std::lock_guard lock(mutex_);
          const auto now = Clock::now();
          auto& last = last_progress_[id];
          if (fraction < 1.0 && last != Clock::time_point{} &&
              std::chrono::duration<double>(now - last).count() < options_.progress_min_interval_s)
            return;
          last = now;
          if (auto it = job_clients_.find(id); it != job_clients_.end()) client = it->second;
        }
        publish_("progress", {{"class", "PROGRESS"}, {"job", id}, {"kind", kind}, {"fraction", fraction}, {"message", message}}, client);
      },
      [this](uint64_t id, const std::string& kind, const Result<nlohmann::json>& result, double seconds) {
        nlohmann::json done = {{"class", "DONE"}, {"job", id}, {"kind", kind}, {"ok", result.ok()}, {"seconds", seconds}};
        if (result.ok()) done["result"] = *result;
        else done["error"] = status_json(result.status());
        std::optional<ClientId> client;
        {
          std::lock_guard lock(mutex_);
          if (auto it = job_clients_.find(id); it != job_clients_.end()) client = it->second;
          job_clients_.erase(id);
          last_progress_.erase(id);
          last_results_[kind] = done;
        }
        if (!result.ok() && is_device_fault(result.status())) {
          enter_fault(result.status());
        } else {
          const State s = state_.state();
          if (s == State::kCalibrating || s == State::kSolving) state_.end(s);
        }
        publish_("job", std::move(done), client);
      },
      [this](uint64_t id, const std::string& kind, const std::string& message) {
        std::optional<ClientId> client;
        {
          std::lock_guard lock(mutex_);
          if (auto it = job_clients_.find(id); it != job_clients_.end()) client = it->second;
        }
        publish_("progress", {{"class", "PROMPT"}, {"job", id}, {"kind", kind}, {"message", message}}, client);
      });
  monitor_ = std::thread([this] { monitor(); });
}

Controller::~Controller() { shutdown(); }

void Controller::shutdown() {
  if (stopping_.exchange(true)) {
    if (monitor_.joinable()) monitor_.join();
    return;
  }
  monitor_cv_.notify_all();
  if (monitor_.joinable()) monitor_.join();
  jobs_->cancel_and_join();
  end_stream("daemon stopping");
}

nlohmann::json Controller::status_object() const {
  nlohmann::json s = {{"class", "STATUS"},
                      {"state", state_name(state_.state())},
                      {"detail", state_.detail()},
                      {"seconds_in_state", state_.seconds_in_state()}};
  const uint64_t job = jobs_->running_id();
  s["job"] = job ? nlohmann::json{{"id", job}, {"kind", jobs_->running_kind()}} : nlohmann::json(nullptr);
  {
    std::lock_guard lock(mutex_);
    if (stream_) s["stream"] = stream_->stats().to_json();
    else if (last_stream_stats_) s["stream"] = last_stream_stats_->to_json();
    else s["stream"] = nullptr;
    s["streaming"] = stream_ != nullptr;
    s["faults"] = {{"count", faults_}, {"recoveries", recoveries_}, {"last", last_fault_}};
    nlohmann::json last = nlohmann::json::object();
    for (auto it = last_results_.begin(); it != last_results_.end(); ++it) {
      last[it.key()] = {{"ok", (*it)["ok"]}, {"job", (*it)["job"]}, {"seconds", (*it)["seconds"]}};
    }
    s["last_jobs"] = last;
  }
  s["rig"] = bench_->describe();
  if (server_stats_) s["server"] = server_stats_();
  return s;
}

nlohmann::json Controller::start_job(Session& session, const Request& request, State busy, const std::string& kind,
                                     JobRunner::Work work) {
  if (Status s = state_.begin(busy, kind, request.cmd); !s.ok()) return error_reply(s, request.id);
  // Hold the lock across start so the job's first progress event finds its client.
  std::lock_guard lock(mutex_);
  Result<uint64_t> id = jobs_->start(kind, std::move(work));
  if (!id.ok()) {
    state_.end(busy);
    return error_reply(id.status(), request.id);
  }
  job_clients_[*id] = session.id;
  return {{"class", "ACCEPTED"}, {"job", *id}, {"kind", kind}, {"state", state_name(busy)}};
}

nlohmann::json Controller::handle(Session& session, const Request& request) {
  const std::string& cmd = request.cmd;
  auto refuse = [&](const Status& s) { return error_reply(s, request.id); };

  if (state_.state() == State::kFault && !allowed_in_any_state(cmd) && !(cmd == "stage")) {
    return refuse(state_.check(cmd, {}));
  }

  if (cmd == "status") {
    if (Status s = parse_no_fields(request); !s.ok()) return refuse(s);
    return status_object();
  }
  if (cmd == "subscribe") {
    Result<SubscribeRequest> q = parse_subscribe(request);
    if (!q.ok()) return refuse(q.status());
    for (const auto& e : q->events) {
      if (q->enable) session.topics.insert(e);
      else session.topics.erase(e);
    }
    return {{"class", "SUBSCRIBED"}, {"events", std::vector<std::string>(session.topics.begin(), session.topics.end())}};
  }
  if (cmd == "cancel") {
    Result<CancelRequest> q = parse_cancel(request);
    if (!q.ok()) return refuse(q.status());
    const uint64_t running = jobs_->running_id();
    if (Status s = jobs_->cancel(q->job); !s.ok()) return refuse(s);
    return {{"class", "CANCEL"}, {"job", running}, {"requested", true}};
  }
  if (cmd == "shutdown") {
    if (Status s = parse_no_fields(request); !s.ok()) return refuse(s);
    if (shutdown_hook_) shutdown_hook_();
    return {{"class", "BYE"}};
  }
  if (cmd == "load_scene") {
    Result<LoadSceneRequest> q = parse_load_scene(request);
    if (!q.ok()) return refuse(q.status());
    if (Status s = state_.check(cmd, {State::kIdle}); !s.ok()) return refuse(s);
    Result<nlohmann::json> r = bench_->load_scene(*q);
    if (!r.ok()) return refuse(r.status());
    nlohmann::json reply = *r;
    reply["class"] = "SCENE";
    return reply;
  }
  if (cmd == "show") {
    Result<ShowRequest> q = parse_show(request);
    if (!q.ok()) return refuse(q.status());
    if (Status s = state_.check(cmd, {State::kIdle}); !s.ok()) return refuse(s);
    Result<nlohmann::json> r = bench_->show(*q);
    if (!r.ok()) {
      if (is_device_fault(r.status())) enter_fault(r.status());
      return refuse(r.status());
    }
    nlohmann::json reply = *r;
    reply["class"] = "SHOWN";
    return reply;
  }
  if (cmd == "solve") {
    Result<SolveRequest> q = parse_solve(request);
    if (!q.ok()) return refuse(q.status());
    return start_job(session, request, State::kSolving, "solve", [this, q = *q](JobContext& job) { return bench_->solve(q, job); });
  }
  if (cmd == "calibrate_axis") {
    Result<CalibrateAxisRequest> q = parse_calibrate_axis(request);
    if (!q.ok()) return refuse(q.status());
    return start_job(session, request, State::kCalibrating, q->interactive ? "calibrate_axis_interactive" : "calibrate_axis",
                     [this, q = *q](JobContext& job) { return bench_->calibrate_axis(q, job); });
  }
  if (cmd == "axis_key") {
    Result<AxisKeyRequest> q = parse_axis_key(request);
    if (!q.ok()) return refuse(q.status());
    if (Status s = state_.check(cmd, {State::kCalibrating}); !s.ok()) return refuse(s);
    if (Status s = bench_->axis_key(*q); !s.ok()) return refuse(s);
    return {{"class", "KEY"}, {"key", q->key}};
  }
  if (cmd == "calibrate_color") {
    Result<CalibrateColorRequest> q = parse_calibrate_color(request);
    if (!q.ok()) return refuse(q.status());
    return start_job(session, request, State::kCalibrating, "calibrate_color",
                     [this, q = *q](JobContext& job) { return bench_->calibrate_color(q, job); });
  }
  if (cmd == "sweep") {
    Result<SweepRequest> q = parse_sweep(request);
    if (!q.ok()) return refuse(q.status());
    return start_job(session, request, State::kCalibrating, "sweep", [this, q = *q](JobContext& job) { return bench_->sweep(q, job); });
  }
  if (cmd == "stage") {
    Result<StageRequest> q = parse_stage(request);
    if (!q.ok()) return refuse(q.status());
    if (q->action == "status") {
      Result<nlohmann::json> r = bench_->stage_status();
      if (!r.ok()) return refuse(r.status());
      nlohmann::json reply = *r;
      reply["class"] = "STAGE";
      return reply;
    }
    if (q->action == "stop" && jobs_->running_kind().rfind("stage_", 0) == 0) {
      (void)jobs_->cancel();
      return {{"class", "STAGE"}, {"action", "stop"}, {"requested", true}};
    }
    if (state_.state() == State::kFault) return refuse(state_.check(cmd, {}));
    return start_job(session, request, State::kCalibrating, "stage_" + q->action,
                     [this, q = *q](JobContext& job) { return bench_->stage_motion(q, job); });
  }
  if (cmd == "sim_fault") {
    Result<SimFaultRequest> q = parse_sim_fault(request);
    if (!q.ok()) return refuse(q.status());
    Result<nlohmann::json> r = bench_->sim_fault(*q);
    if (!r.ok()) return refuse(r.status());
    nlohmann::json reply = *r;
    reply["class"] = "SIM_FAULT";
    return reply;
  }
  if (cmd == "sim_truth") {
    if (Status s = parse_no_fields(request); !s.ok()) return refuse(s);
    Result<nlohmann::json> r = bench_->sim_truth();
    if (!r.ok()) return refuse(r.status());
    nlohmann::json reply = *r;
    reply["class"] = "SIM_TRUTH";
    return reply;
  }
  if (cmd == "stream_start") return handle_stream_start(session, request);
  if (cmd == "stream_stop") {
    if (Status s = parse_no_fields(request); !s.ok()) return refuse(s);
    return handle_stream_stop();
  }
  std::string known;
  for (const auto& c : command_names()) known += (known.empty() ? "" : ", ") + c;
  return refuse(InvalidArgument("request.cmd: unknown command '" + cmd + "' (known: " + known + ")"));
}

nlohmann::json Controller::handle_stream_start(Session& session, const Request& request) {
  (void)session;
  Result<StreamStartRequest> q = parse_stream_start(request);
  if (!q.ok()) return error_reply(q.status(), request.id);
  if (Status s = state_.begin(State::kStreaming, "stream " + q->source, request.cmd); !s.ok()) return error_reply(s, request.id);
  Result<StreamSetup> setup = bench_->stream(*q);
  if (!setup.ok()) {
    if (is_device_fault(setup.status())) enter_fault(setup.status());
    else state_.end(State::kStreaming);
    return error_reply(setup.status(), request.id);
  }
  auto on_frame = [this](const FrameReport& r) { publish_("frame", r.to_json(), std::nullopt); };
  auto on_fault = [this](const Status& s) { enter_fault(s); };
  Result<std::unique_ptr<StreamPipeline>> pipeline =
      StreamPipeline::start(std::move(setup->stages), setup->options, on_frame, on_fault);
  if (!pipeline.ok()) {
    state_.end(State::kStreaming);
    return error_reply(pipeline.status(), request.id);
  }
  {
    std::lock_guard lock(mutex_);
    stream_ = std::move(*pipeline);
    last_stream_stats_.reset();
  }
  nlohmann::json reply = {{"class", "STREAM"}, {"streaming", true}, {"stream", setup->description}};
  reply["options"] = {{"source_fps", setup->options.source_fps}, {"display_fps", setup->options.display_fps},
                      {"queue_depth", setup->options.queue_depth}, {"duration_s", setup->options.duration_s}};
  return reply;
}

nlohmann::json Controller::handle_stream_stop() {
  {
    std::lock_guard lock(mutex_);
    if (!stream_) return error_reply(state_.check("stream_stop", {State::kStreaming}).ok()
                                         ? FailedPrecondition("stream_stop: no stream is running")
                                         : state_.check("stream_stop", {State::kStreaming}));
  }
  end_stream("stopped by request");
  std::lock_guard lock(mutex_);
  nlohmann::json reply = {{"class", "STREAM"}, {"streaming", false}};
  if (last_stream_stats_) reply["stats"] = last_stream_stats_->to_json();
  return reply;
}

void Controller::end_stream(const char* why) {
  std::unique_ptr<StreamPipeline> pipeline;
  {
    std::lock_guard lock(mutex_);
    pipeline = std::move(stream_);
  }
  if (!pipeline) return;
  pipeline->stop();
  const StreamStats stats = pipeline->stats();
  pipeline.reset();  // joins the stage threads (outside the lock: they may be entering the fault state)
  bench_->stream_ended(stats);
  {
    std::lock_guard lock(mutex_);
    last_stream_stats_ = stats;
  }
  state_.end(State::kStreaming);
  nlohmann::json end = {{"class", "STREAM_END"}, {"why", why}, {"stats", stats.to_json()}};
  publish_("job", end, std::nullopt);
  publish_("frame", std::move(end), std::nullopt);
}

void Controller::enter_fault(const Status& status) {
  {
    std::lock_guard lock(mutex_);
    last_fault_ = status.to_string();
    ++faults_;
  }
  log::warn("frod: fault: " + status.to_string());
  state_.fault(status.to_string());
  publish_("fault", {{"class", "FAULT"}, {"state", "fault"}, {"reason", status.to_string()}}, std::nullopt);
  monitor_cv_.notify_all();
}

void Controller::monitor() {
  auto last_health = Clock::now();
  while (!stopping_.load()) {
    {
      std::unique_lock lock(monitor_mutex_);
      monitor_cv_.wait_for(lock, options_.monitor_period, [&] { return stopping_.load(); });
    }
    if (stopping_.load()) break;
    bool stream_over = false;
    {
      std::lock_guard lock(mutex_);
      stream_over = stream_ && !stream_->running();
    }
    if (stream_over) end_stream(state_.state() == State::kFault ? "device fault" : "finished");

    const auto now = Clock::now();
    if (now - last_health < options_.health_period) continue;
    last_health = now;
    const State s = state_.state();
    if (s == State::kIdle) {
      Status health = bench_->check_devices();
      if (!health.ok() && is_device_fault(health)) enter_fault(health);
    } else if (s == State::kFault && !jobs_->running()) {
      {
        std::lock_guard lock(mutex_);
        if (stream_) continue;
      }
      if (bench_->reconnect().ok() && bench_->check_devices().ok()) {
        {
          std::lock_guard lock(mutex_);
          ++recoveries_;
        }
        log::info("frod: devices answer again; back to idle");
        state_.recovered();
        publish_("fault", {{"class", "RECOVERED"}, {"state", "idle"}}, std::nullopt);
      }
    }
  }
}

}  // namespace fro::daemon
