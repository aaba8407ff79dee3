//! Randomness from the operating system, for everything that must not be guessed: API keys,
//! session and CSRF tokens, signing seeds.

use rand::RngCore;

/// `N` random bytes from the OS.
pub fn random_bytes<const N: usize>() -> [u8; N] {
    let mut b = [0u8; N];
    rand::rngs::OsRng.fill_bytes(&mut b);
    b
}

/// 32 random bytes from the OS, hex.
pub fn random_hex32() -> String {
    hex::encode(random_bytes::<32>())
}
