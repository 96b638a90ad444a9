/* Packet builder for the shared 2FSOOK line code (occjax/protocol.py, tests/vectors/line_code.json).
 *   paper : sync 00   + Manchester(ID, MSB first; bit 1 -> 10, bit 0 -> 01)
 *   robust: sync 0001 + Manchester(ID bits, MSB first, then one even-parity bit)
 * Symbols are packed LSB-first: symbol k is bit (k & 7) of byte k >> 3. */
#ifndef RIG_PACKET_H
#define RIG_PACKET_H
#include <stdint.h>

#define RIG_PACKET_MAX 38 /* robust framing, 16-bit IDs: 4 + 2 * 17 */
#define RIG_PACKET_BYTES 5

/* Returns the packet length in symbols, or 0 if the arguments are invalid. */
uint8_t rig_packet_build(uint16_t id, uint8_t id_bits, uint8_t framing, uint8_t out[RIG_PACKET_BYTES]);

static inline uint8_t rig_packet_symbol(const uint8_t pkt[RIG_PACKET_BYTES], uint8_t k)
{
    return (uint8_t)((pkt[k >> 3] >> (k & 7)) & 1u);
}

#endif
