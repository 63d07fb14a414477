// Compiles pch.h once; the TORCH modules reuse it.
