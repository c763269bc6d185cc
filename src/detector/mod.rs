//! Mask R-CNN as torchvision builds it (thesis section 3.4.1, Appendix A), in native Burn modules.
//! So far: the ResNet-FPN backbone with torchvision's weights; the RPN, RoIAlign and the box and mask
//! heads follow.

pub mod backbone;
pub mod weights;
