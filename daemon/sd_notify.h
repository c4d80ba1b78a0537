// systemd readiness without libsystemd: the sd_notify datagram protocol is one sendmsg of
// "READY=1\n..." to the Unix socket named by $NOTIFY_SOCKET (a path, or '@' for the abstract
// namespace). Without $NOTIFY_SOCKET (not started by systemd) it does nothing and returns Ok.
#pragma once

#include <string>

#include "core/status.h"

namespace fro::daemon {

// Sends `state` ("READY=1\nSTATUS=serving\n", "STOPPING=1") to the service manager, if any.
Status sd_notify_send(const std::string& state);

}  // namespace fro::daemon
