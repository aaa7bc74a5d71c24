// node-mavlink as a second MAVLink 2 implementation for the tests (stdin: one JSON request, stdout: JSON).
//   {"op": "decode", "key": HEX, "bytes": HEX}  -> [{msgid, name, sysid, compid, seq, crc_ok, signed,
//                                                  signature_ok, link_id, timestamp, fields}, ...]
//   {"op": "encode", "key": HEX, "messages": [{name, sysid, compid, seq, link_id, timestamp_ms, fields}]}
//                                               -> [HEX frame, ...] (signed when key is given)
const path = require('path');
const nm = require(path.join(__dirname, '..', '..', '.node', 'node_modules', 'node-mavlink'));
const { Readable } = require('stream');

const REGISTRY = { ...nm.minimal.REGISTRY, ...nm.common.REGISTRY };
const plain = (v) => (typeof v === 'bigint' ? Number(v) : Array.isArray(v) ? v.map(plain) : v);

async function decode(req) {
  const key = req.key ? Buffer.from(req.key, 'hex') : null;
  const out = [];
  const reader = Readable.from([Buffer.from(req.bytes, 'hex')])
    .pipe(new nm.MavLinkPacketSplitter({}, { onCrcError: () => out.push({ crc_ok: false }) }))
    .pipe(new nm.MavLinkPacketParser());
  for await (const packet of reader) {
    const clazz = REGISTRY[packet.header.msgid];
    const rec = { msgid: packet.header.msgid, sysid: packet.header.sysid, compid: packet.header.compid,
                  seq: packet.header.seq, crc_ok: true, signed: !!packet.signature };
    if (clazz) {
      rec.name = clazz.MSG_NAME;
      const data = packet.protocol.data(packet.payload, clazz);
      rec.fields = {};
      for (const f of clazz.FIELDS) rec.fields[f.source] = plain(data[f.name]);
    }
    if (packet.signature) {
      rec.link_id = packet.signature.linkId;
      rec.timestamp = packet.signature.timestamp;
      rec.signature_ok = key ? packet.signature.matches(key) : null;
    }
    out.push(rec);
  }
  return out;
}

function encode(req) {
  const key = req.key ? Buffer.from(req.key, 'hex') : null;
  return req.messages.map((m) => {
    const clazz = Object.values(REGISTRY).find((c) => c.MSG_NAME === m.name);
    const msg = new clazz();
    for (const f of clazz.FIELDS) if (f.source in m.fields) msg[f.name] = m.fields[f.source];
    const proto = new nm.MavLinkProtocolV2(m.sysid, m.compid, key ? nm.MavLinkProtocolV2.IFLAG_SIGNED : 0);
    let buf = proto.serialize(msg, m.seq);
    if (key) buf = proto.sign(buf, m.link_id, key, m.timestamp_ms);
    return buf.toString('hex');
  });
}

let input = '';
process.stdin.on('data', (d) => { input += d; });
process.stdin.on('end', async () => {
  const req = JSON.parse(input);
  const res = req.op === 'decode' ? await decode(req) : encode(req);
  process.stdout.write(JSON.stringify(res));
});
