# core/: the project's vocabulary (Status/Result, strict JSON reading, atomic files, logging, the host probe).
# No physics and no hardware; every module may use it.
fro_module(core DEPS nlohmann_json::nlohmann_json PRIVATE_DEPS spdlog::spdlog Threads::Threads)
