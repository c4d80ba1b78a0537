// The frame codec and the messages: round trips of every message, and every malformed frame.
#include <gtest/gtest.h>

#include <random>
#include <string>

#include "firmware-host/protocol.h"

namespace fro::firmware {
namespace {

std::vector<Message> every_message() {
  Identity id;
  id.fw_major = 1;
  id.fw_minor = 2;
  id.fw_patch = 3;
  id.capabilities = kCapStage | kCapFrameSync;
  id.soft_min_mdeg = -60000;
  id.soft_max_mdeg = 60000;
  id.max_speed_mdeg_s = 20000;
  id.accel_mdeg_s2 = 80000;
  id.layer_count = 2;
  id.serial = "FRO-0042";
  return {
      Hello{1, 1, 0xdeadbeef},
      IdentifyRequest{},
      HomeRequest{},
      MoveAbsolute{-12345},
      MoveRelative{5000},
      StopRequest{},
      StatusRequest{},
      SetBrightness{1, 750},
      FrameSync{77, 250},
      HelloReply{1, 1, 1},
      id,
      MoveAccepted{MessageType::kHomeReply, 3, 0},
      MoveAccepted{MessageType::kMoveAbsoluteReply, 4, -12345},
      MoveAccepted{MessageType::kMoveRelativeReply, 5, 7000},
      StopReply{9},
      StatusReply{-1500, 2000, kFlagMoving | kFlagHomed, kFaultStall, 12},
      BrightnessReply{0, 1000},
      FrameSyncReply{77, 0x0102030405060708ull},
      Nack{MessageType::kMoveAbsolute, NackReason::kNotHomed, "home first"},
      MoveComplete{4, -12345, MoveOutcome::kReached},
      LimitHit{6, -70000, kFlagHardLimitMin},
      FaultEvent{7, 100, kFaultStall | kFaultDriver},
  };
}

Frame frame_of(MessageType type, std::vector<uint8_t> payload, uint16_t seq = 1) { return Frame{type, seq, std::move(payload)}; }

TEST(Crc16, MatchesTheCcittFalseCheckValue) {
  const std::string check = "123456789";
  EXPECT_EQ(crc16_ccitt(std::span(reinterpret_cast<const uint8_t*>(check.data()), check.size())), 0x29b1);
  EXPECT_EQ(crc16_ccitt({}), 0xffff);
}

TEST(Codec, EveryMessageRoundTrips) {
  uint16_t seq = 100;
  for (const Message& m : every_message()) {
    const Frame f = encode_message(m, seq);
    EXPECT_EQ(f.type, message_type(m));
    const std::vector<uint8_t> bytes = encode_frame(f);
    ASSERT_LE(bytes.size(), kMaxFrameSize);
    Result<DecodedFrame> d = decode_frame(bytes);
    ASSERT_TRUE(d.ok()) << message_type_name(f.type) << ": " << d.status().to_string();
    EXPECT_EQ(d->consumed, bytes.size());
    EXPECT_EQ(d->frame, f);
    Result<Message> back = decode_message(d->frame);
    ASSERT_TRUE(back.ok()) << message_type_name(f.type) << ": " << back.status().to_string();
    EXPECT_EQ(*back, m) << message_type_name(f.type);
    ++seq;
  }
}

TEST(Codec, FrameLayoutIsAsDocumented) {
  const std::vector<uint8_t> b = encode_frame(encode_message(MoveAbsolute{0x01020304}, 0xabcd));
  ASSERT_EQ(b.size(), kHeaderSize + 4 + kCrcSize);
  EXPECT_EQ(b[0], 0xa5);
  EXPECT_EQ(b[1], 0x5a);
  EXPECT_EQ(b[2], kFrameVersion);
  EXPECT_EQ(b[3], 0x04);
  EXPECT_EQ(b[4], 0xcd);  // seq, little-endian
  EXPECT_EQ(b[5], 0xab);
  EXPECT_EQ(b[6], 4);  // length
  EXPECT_EQ(b[7], 0);
  EXPECT_EQ(b[8], 0x04);  // payload, little-endian
  EXPECT_EQ(b[11], 0x01);
  const uint16_t crc = crc16_ccitt(std::span<const uint8_t>(b).subspan(2, b.size() - 4));
  EXPECT_EQ(b[12], crc & 0xff);
  EXPECT_EQ(b[13], crc >> 8);
}

TEST(Codec, LongStringsAreCutToTheirLimit) {
  Identity id;
  id.serial = std::string(100, 'x');
  Result<Message> back = decode_message(encode_message(id, 1));
  ASSERT_TRUE(back.ok()) << back.status().to_string();
  EXPECT_EQ(std::get<Identity>(*back).serial.size(), kMaxSerialLength);
  Nack n{MessageType::kHome, NackReason::kBusy, std::string(1000, 'y')};
  const Frame f = encode_message(n, 1);
  EXPECT_LE(f.payload.size(), kMaxPayload);
  EXPECT_TRUE(decode_message(f).ok());
}

TEST(MalformedFrame, EmptyAndTruncatedAreRefusedWithTheirSize) {
  EXPECT_EQ(decode_frame({}).status().code(), ErrorCode::kParse);
  const std::vector<uint8_t> good = encode_frame(encode_message(StatusReply{}, 5));
  for (size_t n = 1; n < good.size(); ++n) {
    Result<DecodedFrame> d = decode_frame(std::span(good).first(n));
    ASSERT_FALSE(d.ok()) << n;
    EXPECT_EQ(d.status().code(), ErrorCode::kParse);
    EXPECT_NE(d.status().message().find("truncated"), std::string::npos) << d.status().message();
  }
}

TEST(MalformedFrame, BadSyncVersionAndLengthAreNamed) {
  std::vector<uint8_t> b = encode_frame(encode_message(StopRequest{}, 1));
  auto expect_error = [](std::vector<uint8_t> bytes, const std::string& words) {
    Result<DecodedFrame> d = decode_frame(bytes);
    ASSERT_FALSE(d.ok());
    EXPECT_NE(d.status().message().find(words), std::string::npos) << d.status().message();
  };
  auto c = b;
  c[0] = 0x00;
  expect_error(c, "bad sync byte 0x00 at offset 0");
  c = b;
  c[1] = 0x11;
  expect_error(c, "bad sync byte 0x11 at offset 1");
  c = b;
  c[2] = 7;
  expect_error(c, "unsupported frame version 7");
  c = b;
  c[6] = 0xff;  // length 255 > 240
  expect_error(c, "payload length 255 over the limit of 240");
  c = b;
  c[7] = 0x01;  // length 256
  expect_error(c, "payload length 256");
}

TEST(MalformedFrame, EverySingleBitFlipIsCaught) {
  const std::vector<uint8_t> good = encode_frame(encode_message(StatusReply{123, 456, kFlagHomed, 0, 9}, 42));
  for (size_t i = 0; i < good.size(); ++i) {
    for (int bit = 0; bit < 8; ++bit) {
      auto b = good;
      b[i] ^= static_cast<uint8_t>(1u << bit);
      Result<DecodedFrame> d = decode_frame(b);
      // A flip in the length field may also read as truncated or over-long; never as a frame.
      EXPECT_FALSE(d.ok() && d->frame == decode_frame(good)->frame) << "byte " << i << " bit " << bit;
      EXPECT_FALSE(d.ok()) << "byte " << i << " bit " << bit;
    }
  }
}

TEST(MalformedFrame, CrcMismatchSaysBothValues) {
  auto b = encode_frame(encode_message(HomeRequest{}, 3));
  b.back() ^= 0x10;
  Result<DecodedFrame> d = decode_frame(b);
  ASSERT_FALSE(d.ok());
  EXPECT_NE(d.status().message().find("CRC mismatch: frame says 0x"), std::string::npos) << d.status().message();
}

TEST(MalformedMessage, WrongPayloadLengthNamesTheTypeAndBothLengths) {
  Result<Message> m = decode_message(frame_of(MessageType::kMoveAbsolute, {1, 2, 3}));
  ASSERT_FALSE(m.ok());
  EXPECT_EQ(m.status().message(), "MOVE_ABS: payload of 3 bytes, expected 4");
  for (const Message& good : every_message()) {
    Frame f = encode_message(good, 1);
    // One byte too many and one too few: always refused.
    Frame longer = f;
    longer.payload.push_back(0);
    EXPECT_FALSE(decode_message(longer).ok()) << message_type_name(f.type) << " + 1 byte";
    if (!f.payload.empty()) {
      Frame shorter = f;
      shorter.payload.pop_back();
      EXPECT_FALSE(decode_message(shorter).ok()) << message_type_name(f.type) << " - 1 byte";
    }
  }
}

TEST(MalformedMessage, BadFieldValuesAreRefused) {
  auto expect_error = [](Frame f, const std::string& words) {
    Result<Message> m = decode_message(f);
    ASSERT_FALSE(m.ok()) << words;
    EXPECT_NE(m.status().message().find(words), std::string::npos) << m.status().message();
  };
  expect_error(frame_of(static_cast<MessageType>(0x3c), {}), "unknown message type 0x3c");
  expect_error(frame_of(MessageType::kHello, {2, 1, 0, 0, 0, 0}), "min_version 2 > max_version 1");
  expect_error(frame_of(MessageType::kSetBrightness, {0, 0xe9, 0x03}), "permille = 1001");
  expect_error(frame_of(MessageType::kEventMoveComplete, {1, 0, 0, 0, 0, 0, 0, 0, 9}), "unknown outcome 9");
  expect_error(frame_of(MessageType::kEventLimitHit, {1, 0, 0, 0, 0, 0, 0, 0, 3}), "names no limit switch");
  expect_error(frame_of(MessageType::kNack, {0x04, 99, 0}), "unknown reason 99");
  expect_error(frame_of(MessageType::kNack, {0x84, 1, 0}), "is not a request");
  expect_error(frame_of(MessageType::kNack, {0x04, 1, 5, 'a'}), "ends inside a field");
  expect_error(frame_of(MessageType::kNack, {0x04, 1, 1, 'a', 'b'}), "1 bytes after the last field");
  expect_error(frame_of(MessageType::kNack, {0x04, 1, 250}), "over its limit");
  Identity bad;
  bad.soft_min_mdeg = 10;
  bad.soft_max_mdeg = -10;
  expect_error(encode_message(bad, 1), "soft_min_mdeg 10 > soft_max_mdeg -10");
}

TEST(FrameReader, FindsFramesSplitAtEveryByte) {
  std::vector<uint8_t> stream;
  std::vector<Frame> sent;
  uint16_t seq = 1;
  for (const Message& m : every_message()) {
    sent.push_back(encode_message(m, seq++));
    auto b = encode_frame(sent.back());
    stream.insert(stream.end(), b.begin(), b.end());
  }
  FrameReader reader;
  std::vector<Frame> got;
  for (uint8_t byte : stream) {
    reader.push(std::span(&byte, 1));
    while (auto f = reader.next()) got.push_back(*f);
  }
  EXPECT_EQ(got, sent);
  EXPECT_EQ(reader.stats().skipped_bytes, 0u);
  EXPECT_EQ(reader.buffered(), 0u);
}

TEST(FrameReader, SkipsGarbageAndCorruptFramesAndKeepsTheGoodOnes) {
  const auto good1 = encode_frame(encode_message(StatusRequest{}, 1));
  auto corrupt = encode_frame(encode_message(MoveAbsolute{5000}, 2));
  corrupt[9] ^= 0x40;
  const auto good2 = encode_frame(encode_message(HomeRequest{}, 3));
  std::vector<uint8_t> stream = {0x00, 0xa5, 0x13, 0xff};  // garbage, including a lone sync byte
  stream.insert(stream.end(), good1.begin(), good1.end());
  stream.insert(stream.end(), corrupt.begin(), corrupt.end());
  stream.insert(stream.end(), good2.begin(), good2.end());
  FrameReader reader;
  reader.push(stream);
  std::vector<uint16_t> seqs;
  while (auto f = reader.next()) seqs.push_back(f->seq);
  EXPECT_EQ(seqs, (std::vector<uint16_t>{1, 3}));
  EXPECT_EQ(reader.stats().crc_errors, 1u);
  EXPECT_GE(reader.stats().skipped_bytes, 4u + corrupt.size() - 1);
  EXPECT_FALSE(reader.last_error().ok());
}

TEST(FrameReader, RandomGarbageNeverGrowsTheBufferPastOneFrame) {
  std::mt19937 rng(7);
  FrameReader reader;
  for (int i = 0; i < 2000; ++i) {
    std::vector<uint8_t> chunk(1 + rng() % 64);
    for (auto& b : chunk) b = static_cast<uint8_t>(rng() % 4 == 0 ? 0xa5 : rng());
    reader.push(chunk);
    while (reader.next()) {
    }
    ASSERT_LE(reader.buffered(), kMaxFrameSize + 64);
  }
  // And a good frame after all that is still found.
  reader.clear();
  reader.push(encode_frame(encode_message(StopRequest{}, 9)));
  auto f = reader.next();
  ASSERT_TRUE(f.has_value());
  EXPECT_EQ(f->seq, 9);
}

TEST(Units, MillidegreesRoundAndRefuseWhatDoesNotFit) {
  EXPECT_EQ(*degrees_to_millidegrees(5.0, "x"), 5000);
  EXPECT_EQ(*degrees_to_millidegrees(-0.0004, "x"), 0);
  EXPECT_EQ(*degrees_to_millidegrees(1.2345, "x"), 1235);  // rounds half away from zero
  EXPECT_EQ(*degrees_to_millidegrees(-1.2345, "x"), -1235);
  EXPECT_EQ(degrees_to_millidegrees(std::nan(""), "move target").status().message(), "move target must be finite, got nan");
  EXPECT_EQ(degrees_to_millidegrees(3e6, "x").status().code(), ErrorCode::kOutOfRange);
  EXPECT_DOUBLE_EQ(millidegrees_to_degrees(-12345), -12.345);
}

TEST(Names, TypesReasonsAndOutcomesHaveStableNames) {
  EXPECT_EQ(message_type_name(MessageType::kMoveAbsolute), "MOVE_ABS");
  EXPECT_EQ(message_type_name(static_cast<MessageType>(0x3c)), "0x3c");
  EXPECT_EQ(reply_type(MessageType::kGetStatus), MessageType::kStatusReply);
  EXPECT_TRUE(is_request(MessageType::kFrameSync));
  EXPECT_FALSE(is_request(MessageType::kStatusReply));
  EXPECT_TRUE(is_event(MessageType::kEventFault));
  EXPECT_EQ(nack_reason_name(NackReason::kOutOfLimits), "out_of_limits");
  EXPECT_EQ(move_outcome_name(MoveOutcome::kHomed), "homed");
}

}  // namespace
}  // namespace fro::firmware
