//! The one conversion between Burn tensors and host buffers. It fails loudly: a tensor whose
//! values cannot be read as f32 is a bug in the caller (the models are f32 throughout), so it
//! panics naming the dtype instead of returning an empty or partial buffer.

use std::borrow::Cow;

use burn::backend::DType;
use burn::backend::flex::FlexTensor;
use burn::tensor::{Device, Tensor, TensorData};

/// The values of `t`, row-major, as f32 (other float dtypes are converted).
///
/// # Panics
/// When the values cannot be read as f32.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    data_to_vec(t.into_data())
}

/// The values of `data` as f32 (see [`to_vec`]).
///
/// # Panics
/// When the values cannot be read as f32.
pub fn data_to_vec(data: TensorData) -> Vec<f32> {
    let dtype = data.dtype();
    data.convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap_or_else(|e| panic!("host values: a {dtype:?} tensor read as f32: {e:?}"))
}

/// A tensor of `dims` from row-major `data` on `device`.
///
/// # Panics
/// Unless `data` has the size of `dims`.
pub fn from_vec<const D: usize>(data: Vec<f32>, dims: [usize; D], device: &Device) -> Tensor<D> {
    check_len(data.len(), &dims);
    Tensor::from_data(TensorData::new(data, dims), device)
}

/// The values of a `flex` f32 tensor, borrowed where contiguous (inside backend operations).
///
/// # Panics
/// Unless the tensor is f32.
pub fn flex_values(t: &FlexTensor) -> Cow<'_, [f32]> {
    assert_eq!(
        t.dtype(),
        DType::F32,
        "host values: a {:?} tensor",
        t.dtype()
    );
    match t.as_slice::<f32>() {
        Some(v) => Cow::Borrowed(v),
        None => Cow::Owned(data_to_vec(t.clone().into_data())),
    }
}

/// A `flex` tensor of `dims` from row-major `data` (inside backend operations).
///
/// # Panics
/// Unless `data` has the size of `dims`.
pub fn flex_tensor<const D: usize>(data: Vec<f32>, dims: [usize; D]) -> FlexTensor {
    check_len(data.len(), &dims);
    FlexTensor::from_data(TensorData::new(data, dims))
}

fn check_len(len: usize, dims: &[usize]) {
    let want: usize = dims.iter().product();
    assert_eq!(
        len, want,
        "host values: {len} values for a tensor of {dims:?}"
    );
}

/// A feature map `[n, c, h, w]` on the host, row-major: the ResNet body runs on these between
/// its convolutions for inference on `flex` (a model's layers can chain host kernels on these without tensor round trips).
#[derive(Clone, Debug)]
pub struct HostMap {
    pub data: Vec<f32>,
    pub dims: [usize; 4],
}

impl HostMap {
    pub fn from_tensor(t: Tensor<4>) -> Self {
        let dims = t.dims();
        Self {
            data: to_vec(t),
            dims,
        }
    }

    /// Panics unless the data has the dims' size (the fields are public).
    pub(crate) fn check(&self, op: &str) {
        let [n, c, h, w] = self.dims;
        let want = n * c * h * w;
        assert_eq!(self.data.len(), want, "host {op}: data of {:?}", self.dims);
    }

    pub fn into_tensor(self, device: &Device) -> Tensor<4> {
        from_vec(self.data, self.dims, device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_upcast() {
        let dev = Device::flex();
        let t = from_vec(vec![1.0, -2.5, 3.25, 0.0, 5.0, 6.0], [2, 3], &dev);
        assert_eq!(to_vec(t), vec![1.0, -2.5, 3.25, 0.0, 5.0, 6.0]);
        // Half-precision values (exact in f16) come back exactly.
        let half = TensorData::new(
            vec![
                burn::tensor::f16::from_f32(0.5),
                burn::tensor::f16::from_f32(-3.0),
            ],
            [2],
        );
        assert_eq!(data_to_vec(half), vec![0.5, -3.0]);
    }

    #[test]
    #[should_panic(expected = "5 values for a tensor of [2, 3]")]
    fn wrong_length_panics() {
        from_vec(vec![0.0; 5], [2, 3], &Device::flex());
    }
}
