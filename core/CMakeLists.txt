# core/: the project's vocabulary (Status/Result, strict JSON reading, atomic files, logging, the host probe).
# OpenMP only for the host probe's fork-join figure, the runtime the solver's threads use.
# No physics and no hardware; every module may use it.
fro_module(core DEPS nlohmann_json::nlohmann_json PRIVATE_DEPS spdlog::spdlog Threads::Threads OpenMP::OpenMP_CXX)
