"""The one schema every config file starts from (configs/*.py call `base_config()` and change fields).

Keeping the schema in one place means an override of a key that no config has is an error
everywhere, and that the sections below are the whole list of what can be set.
"""

import ml_collections


def base_config() -> ml_collections.ConfigDict:
  """The paper's setup (Dynamic-GAN, 256x256) with STTN's loss weights; unlocked."""
  c = ml_collections.ConfigDict()
  c.seed = 0

  c.model = ml_collections.ConfigDict()
  c.model.height = 256  # input frame size; features are 1/4 of it
  c.model.width = 256
  c.model.channels = 256  # transformer width; split evenly over the heads
  c.model.blocks = 8
  c.model.conv_width = 64  # conv encoder / decoder base width (64 -> 64 -> 128 | 128 -> 64 -> 64)
  # One head per patch size, each (width, height) in feature pixels, as the release lists them.
  c.model.patch_sizes = ((64, 64), (32, 32), (16, 16), (8, 8))
  c.model.encoder_input = "rgb+mask"  # 'rgb' (as released) or 'rgb+mask' (4 input channels)
  c.model.mask_mode = "hole"  # 'none' (as the released weights were trained) or 'hole'
  c.model.dtype = "float32"  # compute dtype: 'float32' or 'bfloat16'; params stay float32
  c.model.remat = False  # rematerialise each transformer block in the backward pass
  # How the networks compute, not what (same parameters, same function; dgan_jax/models/
  # layers.py): 'reference' = Flax's nn.Conv / nn.SpectralNorm, as the paper reads; 'fast' =
  # the CPU speed work (fused q/k/v, 3-D convs as 2-D, grouped D calls). Shipped configs: fast.
  c.model.impl = "reference"
  # With impl 'fast', on the CPU backend: the wide (>= 128 channels in and out) 3x3 stride-1
  # float32 convs by Winograd F(4x4, 3x3) (dgan_jax/models/winograd.py): the same function up to
  # float32 rounding (~1e-5 relative instead of ~1e-6), fewer multiplies;
  # benchmarks/train_step_variants.py (its gain there varies from run to run: see the README).
  c.model.winograd = False
  # 'none' (the paper's network) or 'propagation': the generator also sees the flow-propagated
  # frames and the never-seen mask (dgan_jax/removal/propagation.py) and refines them.
  c.model.prior = "none"
  c.model.residual = True  # with a prior: output = prior + a zero-initialised correction
  # Conv encoder / decoder kernel init: 'normal' (N(0, 0.02), the release's) or 'he'
  # (variance-preserving; what a zero-initialised residual conv needs to get a signal to learn).
  c.model.conv_init = "normal"
  # Residual prior model: where its correction applies. 'hole' (all of it) or 'unseen' (only
  # what no frame showed: there the prior is Telea, elsewhere real pixels are kept as they are).
  c.model.refine_region = "hole"
  # With a prior: extra encoder channels saying where the prior is weak (models/generator.py
  # PRIOR_CONFIDENCE: 'unseen_depth', 'hole_depth'); () = none, as models trained before them.
  c.model.prior_confidence = ()
  c.model.confidence_reach = 1 / 8  # where those depths saturate: a fraction of the shorter side
  c.model.disc_channels = 64  # T-PatchGAN base width (64 -> 128 -> 256 -> 256 -> 256 -> 256)

  c.data = ml_collections.ConfigDict()
  c.data.root = ""  # dataset root; '' = a synthetic dataset generated into the workdir
  c.data.format = "youtube_vos"  # 'youtube_vos', 'davis' or 'frames'
  c.data.split = "train"
  # More training roots of the same format whose `split` videos join data.root's (e.g. real
  # clips from `dgan real-data` beside the synthetic set); evaluation uses data.root only.
  c.data.extra_roots = ()
  c.data.num_frames = 5  # frames per training clip
  # 'sttn' (random sorted or consecutive), 'consecutive', or 'eq10' (neighbours + refs)
  c.data.sampling = "sttn"
  c.data.num_neighbors = 10  # N of eq. 10
  c.data.num_refs = 10  # u of eq. 10
  c.data.flip = True
  # Per-clip photometric augmentation of the training batches, the same on the truth, the
  # frames and the prior: v -> clip(gain * v + offset, 0, 1) on [0, 1] intensities, then
  # v -> 1 - v with probability photometric_invert (reverses the sign of any brightness bias
  # between the prior and the truth). Off at gain (1, 1), offset (0, 0), invert 0.
  c.data.photometric_gain = (1.0, 1.0)  # (min, max), drawn uniformly
  c.data.photometric_offset = (0.0, 0.0)  # (min, max), a fraction of the full range
  c.data.photometric_invert = 0.0
  c.data.mask_source = "random"  # 'random', 'objects' or 'mix'
  c.data.mask_mix = 0.5  # with 'mix': probability of object masks
  c.data.categories = ()  # object masks: meta.json categories to use; () = all objects
  c.data.dilate = 0  # object masks: dilation iterations (3x3 cross), at the model size
  # Random free-form masks (STTN's recipe; dgan_jax/data/masks.py): a Bezier blob whose bounding
  # box is mask_size (min, max) of the frame, still with probability mask_still_prob, else moving
  # from a speed uniform in [0, mask_max_speed] px/frame, changed each frame by Gaussian
  # (speed, angle) steps of standard deviation mask_accel / 2.
  c.data.mask_still_prob = 0.5
  c.data.mask_size = (1 / 3, 1.0)
  c.data.mask_edges = (6, 8)  # Bezier end points, inclusive range
  c.data.mask_ratio = (0.6, 0.8)  # radial perturbation off the circle
  c.data.mask_max_speed = 3.0
  c.data.mask_accel = (3.0, 0.5)  # (px/frame, radians)
  c.data.davis_resolution = "480p"  # DAVIS: JPEGImages/<resolution>/
  c.data.workers = 0  # decoding worker processes (0 = in the main process)
  c.data.on_error = "raise"  # 'raise' or 'skip' (counted and logged)
  # A fixed pool of prior_pool clips per training video (0 = a fresh random clip at every
  # visit): entry (video, k) draws its frames, masks and flip from a generator seeded by
  # (pool_seed, video, k), so its propagation prior can be computed once (`dgan prior-cache`).
  c.data.prior_pool = 0
  c.data.pool_seed = 0
  c.data.prior_cache = ""  # a `dgan prior-cache` folder to read the pool from; '' = compute
  # Synthetic dataset made when data.root is '' (the built-in default).
  c.data.synth_videos = 16
  c.data.synth_frames = 24
  c.data.synth_valid_videos = 4

  c.loss = ml_collections.ConfigDict()
  c.loss.adversarial = "hinge"  # 'hinge', 'nsgan' or 'lsgan'
  # STTN's weights (which the paper says it adopts). The paper prints GAN 1.0 / L1 0.01:
  # `--config=configs/default.py:paper_lambdas`, or set these three keys.
  c.loss.adversarial_weight = 0.01
  c.loss.hole_weight = 1.0
  c.loss.valid_weight = 1.0
  # G's adversarial term is off for the first adversarial_start steps (D still trains), then
  # ramps linearly to adversarial_weight over adversarial_ramp steps: the reconstruction
  # settles before a discriminator that can win pushes the correction around.
  c.loss.adversarial_start = 0
  c.loss.adversarial_ramp = 0
  c.loss.unseen_weight = 0.0  # with a prior: extra L1 over the hole pixels no frame showed
  # With a prior: an extra term over the hole pixels some frame showed (carried, not Telea's),
  # whose small misregistration the context shows, where the unseen part's texture drowns it.
  c.loss.seen_weight = 0.0
  # With a prior: the hole and unseen terms take the residual minus its mean over each clip's
  # unseen pixels (per channel), so a brightness shift of the whole never-seen part earns
  # nothing; a shift term is added with unseen_shift_weight: |mean of pred - truth| there
  # ('residual': still pulls the shift to the training data's typical one) or |mean of
  # pred - prior| ('correction': keeps the network from shifting the prior at all).
  c.loss.unseen_shift_free = False
  c.loss.unseen_shift_weight = 0.1
  c.loss.unseen_shift_of = "residual"
  # The hole and unseen terms' distance: 'l1' (the paper's) or 'l2' (squared; its gradient
  # scales with the error, where L1's is a full-size sign even for a pixel one level off).
  c.loss.reconstruction = "l1"

  c.optim = ml_collections.ConfigDict()
  c.optim.lr = 1e-4  # G and D
  c.optim.b1 = 0.0
  c.optim.b2 = 0.99
  # Step decay of the release: lr * decay_rate ** (min(step, decay_until) // decay_every).
  c.optim.decay_every = 150_000
  c.optim.decay_until = 300_000
  c.optim.decay_rate = 0.1
  c.optim.grad_clip = 0.0  # global-norm clip (G and D each); 0 = off
  # 'step' (the release's decay above) or 'cosine' (lr -> lr * cosine_final over cosine_steps).
  c.optim.schedule = "step"
  c.optim.cosine_steps = 0
  c.optim.cosine_final = 0.1
  c.optim.warmup_steps = 0  # linear lr warmup from 0 over these steps (scales the schedule)

  c.train = ml_collections.ConfigDict()
  c.train.batch_size = 8  # global batch
  c.train.steps = 500_000
  c.train.log_every = 100
  c.train.ckpt_every = 5_000
  c.train.keep_checkpoints = 3
  c.train.sample_every = 5_000  # PNG grid of masked input | output | composite | ground truth
  c.train.eval_clips = 8  # held-out clips for the hole-L1 number
  # Keep each step's freed host memory for the next one and run single-device steps on the
  # calling thread (dgan_jax/host_memory.py): fewer page faults on CPU.
  c.train.reuse_host_memory = True

  c.mesh = ml_collections.ConfigDict()
  c.mesh.data = -1  # devices on the batch axis; -1 = all that the other axes leave
  c.mesh.model = 1  # devices on the parameter-sharding axis

  c.inference = ml_collections.ConfigDict()
  c.inference.neighbor_stride = 5  # window step; neighbours are f - stride .. f + stride
  c.inference.ref_step = 10  # a reference frame every ref_step frames outside the window
  c.inference.dilate = 4  # mask dilation iterations (3x3 cross) before removal
  c.inference.online_ring = 10  # online mode: encoded past frames kept

  # The online (causal) path on a robot, checked by dgan_jax/online_config.py.
  c.online = ml_collections.ConfigDict()
  # px, longer side: the causal propagation (flows, alignment, still test, chains) runs on the
  # frame scaled down to this; the fill is scaled back and pasted inside the hole only (0: off).
  c.online.analysis_side = 320
  # px, longer side: the causal depth completion's flows run on the frame scaled down to this
  # (its chains and depths at full size; 0: the frame's size, the default: at 320 its completed
  # depth was further off on dev, docs/experiments/2026-12-25-depth.md)
  c.online.depth_side = 0
  # px, longer side: depth_side when the causal reprojection runs first (`dgan ros ~reproject
  # true`): the completion then fills only what the ring did not see, and its flows at 320 held
  # the completed depth's error on dev (docs/experiments/2026-12-25-depth-2.md); 0: full size
  c.online.depth_side_reprojected = 320
  # frames the causal depth completion's chains walk back (0: propagation.chains.reach); the
  # previous frame's completed depth is a source, so further back adds next to nothing
  c.online.depth_reach = 4
  c.online.segmentation_side = 320  # px, longer side: the motion segmenter's working size
  # the motion segmenter's DIS preset for the camera's flow: 'ultrafast', 'fast' or 'medium'
  c.online.motion_preset = "medium"
  # frames per person-network run (masks auto/person/fused); between, its last probabilities
  # are carried by the camera motion (counted in the stage table). 1: every frame.
  c.online.person_every = 1
  # person-network crops per side of one input: 2 packs up to four crops, each at a quarter of
  # the input, into one network run (its cost is per input); 1: a crop per input.
  c.online.person_tile = 2
  # > 0: one network pass over the whole frame first, and crops only for moving regions where
  # it sees a person above this probability or one is carried over (0: off).
  c.online.person_scout = 0.0
  # a frame whose dilated mask is empty is output as it is, without the attention blocks and
  # the decoder (the same pixels: nothing is replaced); it is still encoded for the ring.
  c.online.skip_empty_refine = True
  # `dgan ros`: camera frames waiting for removal at most (`~queue_size` overrides it); a new
  # frame pushes out the oldest waiting, counted. 2 rides out a slow frame when removal keeps
  # up on average (SLAM tracks better without gaps), adding at most one removal's wait; 1 gives
  # the freshest frame. Never a growing queue.
  c.online.queue_size = 2
  # ms per frame per stage (0: none); over it, a stage takes its policy (removal/budgets.py).
  c.online.budgets = ml_collections.ConfigDict()
  c.online.budgets.masks_ms = 0.0  # over: the next frames reuse the last mask
  c.online.budgets.propagate_ms = 0.0  # over: the next frames reuse the last flow
  c.online.budgets.refine_ms = 0.0  # over: the next frames skip the model (output the prior)

  # The flow-guided propagation stage (dgan_jax/removal/propagation.py), checked by
  # dgan_jax/propagation_config.py. Units: `px` values are pixels of a frame of
  # `analysis_size` (width, height); a frame of another size scales lengths by the ratio of the
  # diagonals (areas, `px^2`, by its square), rounded where a whole number of pixels is meant,
  # so they cover the same share of the picture at any resolution. At analysis_size itself (the
  # size they were tuned at) they are used as written.
  c.propagation = ml_collections.ConfigDict()
  # Offline colour propagation: 'chained' (flows of neighbours chained, `propagate`) or 'direct'
  # (each source aligned to the target by its own flow, `removal/direct.py`; settings in
  # `direct` below). Direct wins on DEV with given and with automatic masks (whose lag its
  # `undermasked` test guards against): docs/experiments/2026-12-25-guard.md. The online
  # (causal) stage and the depth stage always propagate chained: `mode` names the offline mode.
  c.propagation.mode = "direct"
  c.propagation.analysis_size = (128, 128)
  c.propagation.telea_radius = 3  # px: Telea's radius for what no frame showed

  p = c.propagation.flow = ml_collections.ConfigDict()  # DIS flow between neighbours
  p.preset = "fast"  # 'ultrafast', 'fast' or 'medium'
  p.hole_margin = 3  # px: flow this close to either frame's hole is replaced (completed)
  # The smooth fill that hides the hole from DIS: its Gaussian, a fraction of the longer side.
  p.fill_sigma = 1 / 16

  p = c.propagation.alignment = ml_collections.ConfigDict()  # the completed flow and its check
  p.ransac_threshold = 1.5  # px: inlier distance of the background homography
  p.sample_step = 4  # px between the flow samples the homography is fitted on
  p.min_samples = 12  # fewer background samples than this fit no homography
  # The residual flow's smooth fill in the hole: its Gaussian, a fraction of the longer side.
  p.residual_sigma = 1 / 8
  p.max_motion = 4.0  # longer sides: a homography moving a pixel further is degenerate
  # Forward-backward test (Sundaram et al.): consistent where |F_ab + F_ba(p + F_ab)|^2 <
  # fb_alpha (|F_ab|^2 + |F_ba|^2) + fb_beta. Looser than theirs: a chain is cut by its least
  # consistent link.
  p.fb_alpha = 0.1
  p.fb_beta = 8.0  # px^2

  p = c.propagation.still = ml_collections.ConfigDict()  # the still-camera median fill
  # Frames within `reach` whose ring around the hole matches the target's within `ratio` x or
  # `margin` gray levels + of its nearest neighbour's are co-registered; 0 ratio: off.
  p.ratio = 1.25
  p.margin = 1.0  # gray levels
  p.min_frames = 3  # hole pixels this many co-registered frames show get their median
  p.reach = 60  # frames compared on each side (the causal stage keeps this many)
  p.max_frames = 16  # more co-registered frames: this many evenly spread over them
  p.ring_inner = 2  # px: the compared ring starts this far from the hole
  p.ring = 12  # px: ... and ends this far
  p.min_ring_pixels = 50  # px^2: fewer known ring pixels in both frames: not compared
  p.ring_step = 1  # px between the ring pixels compared, on each axis (the cost stays the same)
  p.trim = 0.9  # the ring error averages this share of the smallest differences
  # The looser test (wider ring, smaller share), used where the target's ring shifted by
  # `loose_shift` px shows a camera move the test would see; 0: off.
  p.loose_shift = 3  # px
  p.loose_ring = 24  # px
  p.loose_trim = 0.7
  p.loose_max_frames = 24

  p = c.propagation.chains = ml_collections.ConfigDict()  # chained flows to other frames
  p.reach = 20  # frames: the furthest a pixel is carried

  p = c.propagation.depth = ml_collections.ConfigDict()  # the depth stage (removal/depth.py)
  p.half_life = 10.0  # frames of distance that halve a carried depth's confidence
  p.max_fit_error = 0.05  # relative rms residual of the motion correction at confidence 0
  p.fit_step = 4  # px between the samples the motion correction is fitted on
  p.min_fit_samples = 30  # fewer samples: no correction, confidence 0
  p.still_agreement = 0.005  # relative median depth difference of a still frame (1 cm at 2 m)
  # The loose still test for depth too (off: a depth median from a moved camera misplaces
  # geometry, and the SLAM runs were measured without it).
  p.loose_still = False

  # Direct alignment (mode 'direct'; `DirectParams` in removal/direct.py documents each field).
  # Its `px` values are pixels of the frame scaled to `analysis_width` (not of analysis_size
  # above): the flows are computed there; a narrower frame is analysed at its own width, so
  # they are its pixels. `inpaint_radius` alone is in pixels of the frame itself. Its still
  # fill uses the `still` settings above (on where both `still` and still.ratio > 0).
  # The default width analyses every frame up to 640 wide at its own size: coarser flows blur
  # the fill (docs/experiments/2026-12-21-prop.md).
  p = c.propagation.direct = ml_collections.ConfigDict()
  p.analysis_width = 640  # px: width the flows are computed at (the height keeps the aspect)
  p.reach = 12  # frames: the furthest source on either side
  p.max_sources = 4  # most sources aligned per target (two flows each)
  p.min_gain = 0.02  # a source must show this share of what is left to fill
  p.flow_preset = "medium"  # DIS: 'ultrafast', 'fast' or 'medium'
  p.hole_margin = 3  # px: flow this close to a hole is replaced by the background's motion
  p.ring = 16  # px: band around the hole the motion is checked on (and averaging scale)
  p.layers = 2  # most homographies (depth layers) of the in-hole motion
  p.residual_sigma = 0.0  # px: Gaussian of each layer's residual fill into the hole (0: off)
  p.ransac_threshold = 0.5  # px: inlier distance of the homographies
  p.fb_alpha = 0.1  # forward-backward test, as alignment.fb_alpha
  p.fb_beta = 8.0  # px^2
  p.residual_max = 12.0  # gray levels: the ring error above which a source is not used
  p.disagree_max = 32.0  # gray levels: two sources differing by more: neither is used
  p.guided = True  # a farther source's flow starts from the nearer one's, scaled
  p.still = True  # the still-camera median (the `still` settings)
  p.still_first = False  # the median before the sources (False: for what they left only)
  p.fallback = "telea"  # what inpaints the rejected and unseen pixels: 'telea' or 'ns'
  p.inpaint_radius = 3  # px: the fallback's radius (see scale_radius)
  p.scale_radius = True  # the radius is px at the reference size, as telea_radius (False: frame px)
  # Sources under automatic masks, which miss a mover for the first frames it shows: a
  # source's mask is united with those of the `carry` frames after it (0: off); a frame whose
  # mask area is below `undermasked` x the median of the frames within `reach` (0: off) gets
  # the union of the `undermasked_carry` frames after it, or (0) is no source. The area test
  # checks a segmenter's masks only: in given masks a smaller mask is a mover that has left.
  p.carry = 0  # frames
  p.undermasked = 0.3  # share of the neighbours' median mask area
  p.undermasked_carry = 0  # frames
  p.undermasked_given = False  # the area test checks masks a user gives too
  # A segmenter's mask region that vanishes away from the edge (a mover that stopped) stays
  # masked in the sources of the next `hold` frames, until a mask touches it again (0: off).
  p.hold = 0  # frames

  # Knowing when propagation is wrong (removal/movers.py, both offline modes): hole pixels whose
  # ring moves unlike the background (the hole on a moving object) are inpainted, not
  # propagated. Lengths are fractions of the analysis frame's longer side.
  p = c.propagation.movers = ml_collections.ConfigDict()
  p.check = True  # on: it flags nothing on dev's other sets (docs/experiments/*-prop-2.md)
  p.width = 320  # px: width the check's flow is computed at (a narrower frame: its own)
  p.gap = 2  # frames between the target and the frame its flow goes to
  p.preset = "medium"  # DIS: 'ultrafast', 'fast' or 'medium' ('fast' misses movers at 128 px)
  p.motion = 0.006  # flow further than this from the background homography's is moving
  p.margin = 0.05  # the judged ring starts this far from the hole
  p.ring = 0.04  # ... and is this wide
  p.share = 0.5  # a hole part whose judged ring moves so for more than this share falls back
  p.attached = 0.5  # ... where that motion carries this share of it onto the other's hole
  # gray levels / px: ring pixels with a weaker corner (structure tensor) are not judged
  p.texture = 2.0
  # gray levels: a moving ring pixel's own flow must match the other frame better than the
  # background's motion by this (5x5 mean); negative: no such test
  p.residual = 1.0
  p.fallback = "telea"  # what inpaints them: 'telea' or 'ns'
  p.inpaint_radius = 3  # px of the frame: the fallback's radius (OpenCV's usual)

  # The causal RGB-D reprojection (dgan_jax/removal/causal_reproject.py: `dgan ros`, `dgan remove
  # --bag` with depth and --intrinsics, slam-eval's `causal` row): a ring of past frames.
  p = c.reproject = ml_collections.ConfigDict()
  p.recent = 4  # frames: the last frames with depth kept
  p.keyframes = 6  # older frames kept (a person who stays hides the same part from the recent)
  p.keyframe_every = 8  # frames between two kept older frames
  # keyframe sources per frame whose pose gets its own refinement (the nearest that fill); 0:
  # the anchor's alone (one pose flow per frame instead of up to three, about the same fill)
  p.refine_sources = 0
  p.refine_passes = 1  # flow refinements of each such pose
  p.flow_step = 0.0075  # grid spacing of the pose fits' correspondences, of the frame diagonal
  p.depth_tolerance = 0.03  # relative depth difference at which a source still saw the point
  p.occluder_margin_m = 0.05  # m: a filled point lies at least this far behind the occluder
  # Keyframes show their own fill as sources (what was seen before the ring's reach carried on)
  p.carry_fill = True
  # px, longer side (0: the frame's size): the sources' depth is splatted into the target (which
  # source fills a hole pixel) on the frames scaled down to this; colour and depth check stay
  # at the frame's size
  p.splat_side = 320
  p.pose_side = 0  # px, longer side (0: the frame's size): the pose fits' flows and PnP
  # the pose fits' flow: 'lk' (sparse pyramidal Lucas-Kanade at the fit's grid points, forward
  # and back; chosen on dev seed 7, docs/experiments/2026-12-25-depth-2.md) or 'dis' (dense DIS
  # medium read at those points)
  p.pose_flow = "lk"
  # px, longer side (0: the pose grid's size): 'dis' pose flows on the frames scaled down to
  # this, scaled back up; the points and PnP stay on the pose grid
  p.flow_side = 0
  # with 'lk': grid spacing of the points tracked and LK's window, both of the frame diagonal
  p.lk_step = 0.015
  p.lk_window = 0.026
  # Every ring frame's measured pixels are tried before any keyframe's carried fill (resampled at
  # every keyframe hop)
  p.raw_first = True
  # Full keyframes drop the most occluded older one, not the oldest (the room seen before the
  # people came stays)
  p.keep_clear = True
  return c
