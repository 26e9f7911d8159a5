// A fixed-size, zero-initialised, 64-byte-aligned array of scalars: the storage of network
// parameters, gradients, optimiser moments and workspaces. 64 bytes is one cache line and
// one AVX-512 register, so every buffer starts on a vector boundary.
#pragma once

#include <algorithm>
#include <cstddef>
#include <new>
#include <span>
#include <type_traits>
#include <utility>

namespace polyak::nn {

inline constexpr std::size_t kBufferAlignment = 64;

// A value: copies are deep, moves steal. The size is fixed at construction.
template <typename T>
class AlignedBuffer {
  static_assert(std::is_trivially_copyable_v<T>, "raw storage: no constructors run");

 public:
  AlignedBuffer() = default;
  explicit AlignedBuffer(std::size_t size) : size_(size), data_(allocate(size)) {
    std::fill_n(data_, size_, T(0));
  }
  AlignedBuffer(const AlignedBuffer& other) : size_(other.size_), data_(allocate(other.size_)) {
    std::copy_n(other.data_, size_, data_);
  }
  AlignedBuffer(AlignedBuffer&& other) noexcept
      : size_(std::exchange(other.size_, 0)), data_(std::exchange(other.data_, nullptr)) {}
  AlignedBuffer& operator=(const AlignedBuffer& other) {
    if (this != &other) {
      if (size_ != other.size_) *this = AlignedBuffer(other);  // reallocate only on resize
      else std::copy_n(other.data_, size_, data_);
    }
    return *this;
  }
  AlignedBuffer& operator=(AlignedBuffer&& other) noexcept {
    std::swap(size_, other.size_);
    std::swap(data_, other.data_);
    return *this;
  }
  ~AlignedBuffer() { release(data_); }

  std::size_t size() const { return size_; }
  T* data() { return data_; }
  const T* data() const { return data_; }
  std::span<T> span() { return {data_, size_}; }
  std::span<const T> span() const { return {data_, size_}; }

 private:
  static T* allocate(std::size_t size) {
    if (size == 0) return nullptr;
    return static_cast<T*>(::operator new(size * sizeof(T), std::align_val_t{kBufferAlignment}));
  }
  static void release(T* p) {
    if (p != nullptr) ::operator delete(p, std::align_val_t{kBufferAlignment});
  }

  std::size_t size_ = 0;
  T* data_ = nullptr;
};

}  // namespace polyak::nn
