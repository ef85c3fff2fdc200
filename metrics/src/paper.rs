//! The paper's reported numbers (GaussianGrasper, Zheng et al., RA-L 2024, Tables I-III),
//! labelled "paper" wherever they are shown. Citations for reference, not results.

/// A Table I row of the paper.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperTable1 {
    /// Our method id the row corresponds to.
    pub method: &'static str,
    /// The paper's row label.
    pub label: &'static str,
    /// mIoU (%).
    pub miou_pct: f64,
    /// Localisation accuracy (%).
    pub accuracy_pct: f64,
    /// Training time per step (s), where reported.
    pub seconds_per_step: Option<f64>,
    /// Time per query (s), where reported.
    pub seconds_per_query: Option<f64>,
    /// Memory (GB), where reported.
    pub memory_gb: Option<f64>,
}

/// Table I of the paper.
pub const TABLE1: [PaperTable1; 5] = [
    PaperTable1 {
        method: "lseg",
        label: "LSeg",
        miou_pct: 26.4,
        accuracy_pct: 40.6,
        seconds_per_step: None,
        seconds_per_query: None,
        memory_gb: None,
    },
    PaperTable1 {
        method: "lerf",
        label: "LERF*",
        miou_pct: 41.3,
        accuracy_pct: 65.1,
        seconds_per_step: Some(0.24),
        seconds_per_query: Some(40.27),
        memory_gb: Some(15.0),
    },
    PaperTable1 {
        method: "ours",
        label: "Ours",
        miou_pct: 58.2,
        accuracy_pct: 87.5,
        seconds_per_step: Some(0.19),
        seconds_per_query: Some(0.22),
        memory_gb: Some(6.0),
    },
    PaperTable1 {
        method: "ours-no-contrastive",
        label: "Ours w/o L_contr",
        miou_pct: 54.3,
        accuracy_pct: 84.7,
        seconds_per_step: Some(0.21),
        seconds_per_query: Some(0.22),
        memory_gb: Some(14.0),
    },
    PaperTable1 {
        method: "ours-no-efd",
        label: "Ours w/o EFD",
        miou_pct: 48.8,
        accuracy_pct: 75.6,
        seconds_per_step: Some(0.82),
        seconds_per_query: Some(0.31),
        memory_gb: Some(57.0),
    },
];

/// Table II of the paper: (method id, label, success rate %).
pub const TABLE2: [(&str, &str, f64); 4] = [
    ("lseg+depth", "LSeg + AnyGrasp", 26.7),
    ("lerf+grasp", "LERF + AnyGrasp", 55.8),
    ("ours-no-normal-filter", "Ours w/o normal filter", 78.3),
    ("ours", "Ours", 85.0),
];

/// A Table III row of the paper.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperTable3 {
    /// Our method id the row corresponds to.
    pub method: &'static str,
    /// The paper's row label.
    pub label: &'static str,
    /// Viewpoints.
    pub viewpoints: u32,
    /// Memory (GB).
    pub memory_gb: f64,
    /// Time (min).
    pub time_min: f64,
}

/// Table III of the paper.
pub const TABLE3: [PaperTable3; 2] = [
    PaperTable3 {
        method: "lerf-full",
        label: "LERF",
        viewpoints: 16,
        memory_gb: 15.0,
        time_min: 30.0,
    },
    PaperTable3 {
        method: "ours-update",
        label: "Ours",
        viewpoints: 5,
        memory_gb: 4.0,
        time_min: 1.0,
    },
];

/// The paper's Table I row for a method id.
pub fn table1(method: &str) -> Option<&'static PaperTable1> {
    TABLE1.iter().find(|r| r.method == method)
}

/// The paper's Table II success rate (%) for a method id.
pub fn table2(method: &str) -> Option<f64> {
    TABLE2.iter().find(|r| r.0 == method).map(|r| r.2)
}

/// The paper's Table III row for a method id.
pub fn table3(method: &str) -> Option<&'static PaperTable3> {
    TABLE3.iter().find(|r| r.method == method)
}
