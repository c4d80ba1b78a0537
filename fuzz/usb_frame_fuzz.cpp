// libFuzzer target for the rig microcontroller's frame parser (firmware-host/protocol.h): the bytes
// that arrive from USB. Checks, beyond "no crash, no out-of-bounds read" (ASan, UBSan):
//  - decode_frame never claims more bytes than it was given;
//  - a decoded frame re-encodes to the very bytes it came from;
//  - a decoded message re-encodes to a frame that decodes to the same message;
//  - FrameReader, fed the same bytes in two different chunkings, finds the same frames, and its
//    buffer stays bounded.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>
#include <vector>

#include "firmware-host/protocol.h"

using namespace fro::firmware;

namespace {

[[noreturn]] void fail() { std::abort(); }

void check_message(const Frame& frame) {
  fro::Result<Message> m = decode_message(frame);
  if (!m.ok()) return;
  const Frame again = encode_message(*m, frame.seq);
  fro::Result<Message> back = decode_message(again);
  if (!back.ok() || !(*back == *m)) fail();
}

std::vector<Frame> read_all(std::span<const uint8_t> bytes, size_t chunk) {
  FrameReader reader;
  std::vector<Frame> frames;
  for (size_t at = 0; at < bytes.size(); at += chunk) {
    reader.push(bytes.subspan(at, std::min(chunk, bytes.size() - at)));
    while (auto f = reader.next()) frames.push_back(std::move(*f));
    if (reader.buffered() > kMaxFrameSize + chunk) fail();
  }
  return frames;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::span<const uint8_t> bytes(data, size);

  fro::Result<DecodedFrame> d = decode_frame(bytes);
  if (d.ok()) {
    if (d->consumed > size || d->consumed < kHeaderSize + kCrcSize) fail();
    const std::vector<uint8_t> re = encode_frame(d->frame);
    if (re.size() != d->consumed || !std::equal(re.begin(), re.end(), data)) fail();
    check_message(d->frame);
  }

  const std::vector<Frame> whole = read_all(bytes, size == 0 ? 1 : size);
  const std::vector<Frame> bytewise = read_all(bytes, 7);
  if (whole != bytewise) fail();
  for (const Frame& f : whole) check_message(f);
  return 0;
}
